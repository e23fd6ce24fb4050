"""The MAPF env in PettingZoo's AEC form, native: agents act one at a time, moves resolve per cycle.

:class:`MAPFAECEnv` holds a :class:`~mapf_env.envs.parallel.MAPFParallelEnv` (its *core*) and
stores each agent's action as it comes; when the last live agent of a cycle has acted, the core
steps once with all of them (the step rule, observations, rewards and infos of the parallel env,
so every option of the core carries over). Between cycles it only does the bookkeeping of the
AEC protocol, with no per-turn dict rebuilding, which is where PettingZoo's generic
``parallel_to_aec`` spends its time (``benchmarks/aec_throughput.py``).

The semantics are exactly those of ``OrderEnforcingWrapper(AssertOutOfBoundsWrapper(
parallel_to_aec(core)))``, the env this module replaced (``tests/test_env_aec.py`` runs both
side by side and compares every ``last()``, ``agents``, ``agent_selection``, ``rewards`` and
``infos``):

* Agents act in ``core.agents`` order. ``last()`` returns the current agent's observation, the
  reward of the last completed cycle (``_cumulative_rewards``), its termination and truncation
  flags and its infos, all from the last completed cycle (from ``reset`` before the first).
* ``rewards`` is the last cycle's rewards until the first agent of the next cycle acts, then 0
  for everyone until that cycle completes.
* When a cycle ends agents (all at once under ``on_goal="stay"``; the removed ones under
  ``"remove"``), ``agents`` becomes the core's live agents followed by the ended ones sorted by
  name (as strings), and each ended agent gets one more turn, in that order, where it must act
  with ``None`` (PettingZoo's "dead step"), before the live agents go on.
* The checks of the two wrappers are built in: an action outside ``Discrete(5)`` (or ``None``
  for a live agent) raises :class:`~mapf_env.errors.InvalidActionError` (the wrapper raised an
  ``AssertionError``); using the env before ``reset`` raises as the wrapper did; ``step`` with
  no agents left warns and does nothing.

``unwrapped`` is this env; the core's read-outs (``instance()``, ``grid``, ``positions``,
``at_goal``, ``num_steps``, ``max_cycles``, ``build_observations``, ...: every public name of
:class:`~mapf_env.envs.parallel.MAPFParallelEnv` that ``AECEnv`` does not define, listed in
``FORWARDED``) are reachable on it directly and as ``env.parallel``.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from typing import Any

import numpy as np
from pettingzoo import AECEnv
from pettingzoo.utils.env_logger import EnvLogger

from mapf_env.envs.parallel import MAPFParallelEnv
from mapf_env.errors import InvalidActionError
from mapf_env.types import NUM_ACTIONS

#: The AEC state that ``reset`` creates: each public name is a property over a private slot,
#: which this module's per-turn code reads and writes directly. Reading one before ``reset``
#: raises AttributeError, as PettingZoo's order-enforcing wrapper did. (Not ``__getattr__``:
#: a class with one loses CPython's specialised attribute access on all its instances, which
#: cost about a third of an AEC turn; nor class-level stand-ins shadowed by instance
#: attributes, which slow every read of those names.)
_STATE = {"agents": "_s_agents", "agent_selection": "_s_sel", "rewards": "_s_rewards",
          "terminations": "_s_terms", "truncations": "_s_truncs", "infos": "_s_infos",
          "_cumulative_rewards": "_s_cum"}


class MAPFAECEnv(AECEnv):
    """The MAPF env as a native PettingZoo ``AECEnv`` (module docstring for the rules).

    Args: those of :class:`~mapf_env.envs.parallel.MAPFParallelEnv`, or ``parallel=`` an
    existing core (then no other argument).
    """

    def __init__(self, *args: Any, parallel: MAPFParallelEnv | None = None,
                 **kwargs: Any) -> None:
        super().__init__()
        if parallel is None:
            parallel = MAPFParallelEnv(*args, **kwargs)
        elif args or kwargs:
            raise TypeError("expected either parallel= or the parallel env's arguments, not both")
        self.parallel = parallel
        self.metadata = {**parallel.metadata, "is_parallelizable": True}
        self.render_mode = parallel.render_mode
        self.possible_agents = parallel.possible_agents
        self.state_space = parallel.state_space
        self._has_reset = False
        self._has_updated = False
        self._slow = True   # step() takes _step_slow (module comment at reset)

    # -- spaces and read-outs of the core --------------------------------------------------------
    def observation_space(self, agent: str):
        return self.parallel.observation_space(agent)

    def action_space(self, agent: str):
        return self.parallel.action_space(agent)

    @property
    def max_cycles(self) -> int:
        return self.parallel.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.parallel.max_cycles = value

    @property
    def build_observations(self) -> bool:
        return self.parallel.build_observations

    @build_observations.setter
    def build_observations(self, value: bool) -> None:
        self.parallel.build_observations = value

    # -- episode --------------------------------------------------------------------------------
    # The per-turn path is ``last`` + ``step``'s fast branch: one flag test, the bounds check,
    # a list store and the next agent. Everything rarer (before reset, no agents left, dead
    # steps, the first turn of a cycle, which clears ``rewards``) takes ``_step_slow``;
    # ``_slow`` says when. The actions of a cycle go into a list in turn order and from there
    # straight into the core's action buffer (``MAPFParallelEnv._advance``), with no dict.
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
        self._has_reset = self._has_updated = True
        self._observations, self.infos = self.parallel.reset(seed=seed, options=options)
        self.agents = self.parallel.agents[:]
        self._rows: np.ndarray | None = None
        self._acts: list[Any] = []
        self._start_cycle(self.agents)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self.rewards = dict.fromkeys(self.agents, 0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0)
        self._skip_agent_selection = None
        self._dead = 0
        self._zero_rewards = dict.fromkeys(self.possible_agents, 0)

    def _start_cycle(self, order: list[str]) -> None:
        core = self.parallel
        self._order = order
        n = len(order)
        if n == len(core.possible_agents):   # every agent, in order: the usual cycle
            if self._rows is not None or len(self._acts) != n:
                self._rows = None
                self._acts = [0] * n   # every turn overwrites its entry: reused
                # struct packs a list of ints into the int64 buffer faster than numpy
                # converts it (about 2x at 400 agents)
                self._pack = struct.Struct(f"={n}q").pack_into
        else:   # where the cycle's actions go in the core's buffer
            self._rows = np.fromiter(map(core._index.__getitem__, order), dtype=np.int64,
                                     count=n)
            self._acts = [0] * n
        self._last = n - 1
        self._turn = 0
        self._slow = True
        self._s_sel = order[0]

    def observe(self, agent: str) -> Any:
        if not self._has_reset:
            EnvLogger.error_observe_before_reset()
        return self._observations[agent]

    def last(self, observe: bool = True) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        try:
            agent = self._s_sel
        except AttributeError:   # before reset, as under the wrapper
            raise AttributeError("agent_selection cannot be accessed before reset") from None
        return (self._observations[agent] if observe else None, self._s_cum[agent],
                self._s_terms[agent], self._s_truncs[agent], self._s_infos[agent])

    def step(self, action: Any) -> None:
        if self._slow:
            self._step_slow(action)
            return
        self._has_updated = True
        if action.__class__ is not int or not 0 <= action < 5:   # 5: NUM_ACTIONS
            action = self._check_action(self._s_sel, action)
        turn = self._turn
        self._acts[turn] = action
        if turn == self._last:
            self._end_cycle()
            return
        turn += 1
        self._turn = turn
        self._s_sel = self._order[turn]

    def _step_slow(self, action: Any) -> None:
        if not self._has_reset:
            EnvLogger.error_step_before_reset()
        self._has_updated = True
        if not self._s_agents:
            EnvLogger.warn_step_after_terminated_truncated()
            return
        agent = self._s_sel
        if self._dead:   # agents ended by the last cycle take their dead steps first, in order
            if action is not None:
                raise InvalidActionError(f"expected None as the action of {agent}, which "
                                         f"has terminated or been truncated, found {action!r}")
            self._dead -= 1
            self._was_dead_step(action)
            return
        # the first turn of a cycle
        if action.__class__ is not int or not 0 <= action < NUM_ACTIONS:
            action = self._check_action(agent, action)
        self._acts[0] = action
        if self._last == 0:
            self._end_cycle()
            return
        # the last cycle's rewards become 0, in place as parallel_to_aec clears them; with
        # every agent in it, from a dict of zeros (C-level update, no per-key Python)
        rewards = self._s_rewards
        if len(rewards) == len(self._zero_rewards):
            rewards.update(self._zero_rewards)
        else:
            rewards.update(dict.fromkeys(rewards, 0))
        self._slow = False
        self._turn = 1
        self._s_sel = self._order[1]

    def _check_action(self, agent: str, action: Any) -> Any:
        if action is not None and self.parallel.action_space(agent).contains(action):
            return action
        raise InvalidActionError(f"expected an action in 0..{NUM_ACTIONS - 1} (wait, up, down, "
                                 f"left, right) for {agent}, found {action!r}")

    def _end_cycle(self) -> None:
        core = self.parallel
        buf = core._action_row
        if self._rows is None:
            self._pack(buf, 0, *self._acts)
        else:   # agents removed earlier wait (they are inactive)
            buf[:] = 0
            buf[self._rows] = self._acts
        obs, rewards, terminations, truncations, infos = core._advance()
        self._observations = obs
        self._s_terms, self._s_truncs, self._s_infos = terminations, truncations, infos
        self._s_rewards = rewards
        self._s_cum = rewards.copy()
        live = core.agents
        if len(live) == len(obs):
            agents = self._s_agents = live[:]
        else:  # the ended agents follow the live ones, sorted by name as parallel_to_aec does
            alive = set(live)
            agents = self._s_agents = live + sorted((a for a in obs if a not in alive), key=str)
        self._slow = True   # dead steps, or the next cycle's first turn
        if live:
            self._start_cycle(live)
        self._dead = len(agents) - len(live)   # the core's live agents are never ended
        if self._dead:
            self._deads_step_first()

    def agent_iter(self, max_iter: int = 2**63) -> Iterator[str]:
        """The agents in turn order until none is left (or ``max_iter`` turns); like the
        order-enforcing wrapper's, it insists on a ``step`` between two turns."""
        if not self._has_reset:
            EnvLogger.error_agent_iter_before_reset()
        # a generator: resuming it is cheaper than __next__
        return _turns(self) if max_iter == 2**63 else _turns_upto(self, max_iter)

    # -- the rest of the API --------------------------------------------------------------------
    def state(self) -> np.ndarray:
        if not self._has_reset:
            EnvLogger.error_state_before_reset()
        return self.parallel.state()

    def render(self) -> Any:
        if not self._has_reset:
            EnvLogger.error_render_before_reset()
        return self.parallel.render()

    def close(self) -> None:
        self.parallel.close()

    def __str__(self) -> str:
        return str(self.metadata.get("name", type(self).__name__))

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_pack", None)   # a struct method: rebuilt on load
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for name, slot in _STATE.items():   # pickled when the state had its public names
            if name in state:
                state[slot] = state.pop(name)
        self.__dict__.update(state)
        if "_acts" in state:
            self._pack = struct.Struct(f"={len(self._acts)}q").pack_into


def _state(name: str, slot: str) -> property:
    def read(self: MAPFAECEnv) -> Any:
        try:
            return getattr(self, slot)
        except AttributeError:
            raise AttributeError(f"{name} cannot be accessed before reset") from None

    def write(self: MAPFAECEnv, value: Any) -> None:
        setattr(self, slot, value)

    return property(read, write, doc=f"The AEC state ``{name}`` (kept in ``{slot}``).")


for _name, _slot in _STATE.items():
    setattr(MAPFAECEnv, _name, _state(_name, _slot))


def _forward(name: str) -> property:
    def read(self: MAPFAECEnv) -> Any:
        return getattr(self.parallel, name)
    return property(read, doc=f"The core's ``{name}`` (:class:`MAPFParallelEnv`).")


#: The core's read-outs reachable on the AEC env: every public name of MAPFParallelEnv that
#: neither AECEnv nor this class defines (methods come back bound to the core), and ``config``.
FORWARDED = tuple(sorted(
    ({name for name in vars(MAPFParallelEnv) if not name.startswith("_")} | {"config"})
    - set(dir(AECEnv)) - set(vars(MAPFAECEnv))
    - {"metadata", "render_mode", "possible_agents", "state_space"}))   # set by __init__
for _name in FORWARDED:
    setattr(MAPFAECEnv, _name, _forward(_name))


def _turns(env: MAPFAECEnv) -> Iterator[str]:
    while env._s_agents:
        assert env._has_updated, "need to call step() or reset() in a loop over `agent_iter`"
        env._has_updated = False
        yield env._s_sel


def _turns_upto(env: MAPFAECEnv, max_iter: int) -> Iterator[str]:
    while env.agents and max_iter > 0:
        max_iter -= 1
        assert env._has_updated, "need to call step() or reset() in a loop over `agent_iter`"
        env._has_updated = False
        yield env.agent_selection
