"""The env state as preallocated struct-of-arrays for a batch of envs (one for PettingZoo).

:class:`MAPFWorld` owns every array the kernels of :mod:`mapf_env.envs.kernels` read and write;
both :class:`~mapf_env.envs.parallel.MAPFParallelEnv` (a batch of one) and
:class:`~mapf_env.envs.batched.BatchedMAPFEnv` are thin adapters over it. Nothing here allocates
per step except what a caller asks for explicitly.
"""

from __future__ import annotations

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.envs import kernels, tasks
from mapf_env.envs.config import EnvConfig
from mapf_env.errors import InvalidActionError
from mapf_env.types import NUM_ACTIONS, UNREACHABLE

# The blocks and the names of their rows (views, see MAPFWorld.__init__); the one-call step
# kernel unpacks them in this order.
_AGENT_I32, _AGENT_BOOL, _AGENT_I8 = kernels.AGENT_I32, kernels.AGENT_BOOL, kernels.AGENT_I8
_CELL_I32, _ENV_I32, _ENV_BOOL = kernels.CELL_I32, kernels.ENV_I32, kernels.ENV_BOOL
_BLOCKS = {"agent_i32": _AGENT_I32, "agent_bool": _AGENT_BOOL, "agent_i8": _AGENT_I8,
           "cell_i32": _CELL_I32, "env_i32": _ENV_I32, "env_bool": _ENV_BOOL}
_VIEW_NAMES = frozenset({name for names in _BLOCKS.values() for name in names}
                        | {"stack", "blocked_pad", "agent_grid", "distances", "distances_t",
                           "_dist_rows", "_dist_cols"})


class MAPFWorld:
    """State of ``num_envs`` envs of ``config.num_agents`` agents on one map.

    Attributes (``E`` envs, ``N`` agents, ``C`` cells; all numpy arrays, updated in place;
    most are views of a few blocks, ``agent_i32`` ``(8, E, N)``, ``agent_bool``, ``agent_i8``,
    ``cell_i32``, ``env_i32``, ``env_bool``, ``pad_maps`` and ``tables``, whose rows are named
    in :mod:`mapf_env.envs.kernels` (``AGENT_I32`` ...): rebinding an attribute would detach
    it from its block, so they are only ever written in place):
        positions, goals: ``(E, N)`` int32 flat cell ids.
        active: ``(E, N)`` bool, False once removed (``on_goal="remove"``).
        at_goal: ``(E, N)`` bool, whether the agent stands on its goal.
        headings: ``(E, N)`` int8, the action of the last executed move (0 before any).
        occupancy: ``(E, C)`` int32, agent index per cell or -1.
        distances: ``(E, N, P)`` BFS distance to each agent's goal on the map padded by
            ``obs_radius`` cells per side (``padded_shape``, ``P`` cells; uint16 with sentinel
            65535 where every distance fits, else int32 with UNREACHABLE; the sentinel also in
            the padding); ``distances_t`` the same tables transposed (padded cell ``(a, b)``
            at ``b * (H + 2r) + a``).
        windows, window_at: ``(E*N, S*S)`` float32 and ``(E, N)``: each agent's window of raw
            distances and the centre it was read around (-1: none), a cache of the
            observation kernel (see ``kernels._refresh_window``).
        blocked_pad: ``(P,)`` float32, 1 for blocked and padding cells.
        agent_grid, agent_mark: ``(E, P)`` float32 picture of the live agents and ``(E, N)``
            the padded cell marked per agent (-1: none): a cache the observation kernel keeps
            in step with ``positions`` and ``active``.
        invalid, collided: ``(E, N)`` bool flags of the last step.
        live_rows: ``(E, N)`` bool scratch: the rows the one-call step observed.
        rewards: ``(E, N)`` float32 of the last step.
        terminated, truncated: ``(E, N)`` bool of the last step.
        step_count, num_on_goal: ``(E,)`` int32 (steps of the current episode, agents on goal).
        returns: ``(E,)`` float64, the current episode's rewards summed over agents and steps.
        env_done: ``(E,)`` bool, set by the last step for envs whose episode ended.
        instances: the Instance each env's episode started from.
        task_cells, task_start, task_len, task_cap, task_cursor: every agent's checkpoint
            sequence (:mod:`mapf_env.envs.tasks`): ``(E, M)`` int32 cells, ``(E, N)`` int64
            slice starts, int32 lengths, capacities and cursors (index of the current goal).
        visits: ``(E, N)`` int32, checkpoints each agent visited in the last step.
        task_key: ``(E,)`` uint64 key of the goal generator (drawn at reset).
        task_flags: ``(E,)`` int64 scratch of the step kernel (1: grow, 2: a goal changed).
        pool_cells, pool_offsets: the goal source's pools (empty: no generator).
        table_goal: ``(E, N)`` int32, the goal each padded distance table holds (-1: none);
            the observation kernel refreshes tables whose goal changed.

    The padded distance tables are allocated on the first observation (an env driven by a
    planner with observations off never holds them: at 4,000 agents on a 164 x 340 map they
    would take about 1 GB).
    """

    # views of the blocks (_bind_views)
    positions: np.ndarray
    goals: np.ndarray
    targets: np.ndarray
    agent_mark: np.ndarray
    window_at: np.ndarray
    task_cursor: np.ndarray
    table_goal: np.ndarray
    stack: np.ndarray
    active: np.ndarray
    at_goal: np.ndarray
    invalid: np.ndarray
    collided: np.ndarray
    reached: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    live_rows: np.ndarray
    headings: np.ndarray
    flags: np.ndarray
    occupancy: np.ndarray
    claims: np.ndarray
    step_count: np.ndarray
    num_on_goal: np.ndarray
    env_done: np.ndarray
    all_envs: np.ndarray
    blocked_pad: np.ndarray
    agent_grid: np.ndarray
    distances: np.ndarray | None
    distances_t: np.ndarray | None
    _dist_rows: np.ndarray
    _dist_cols: np.ndarray

    def __init__(self, config: EnvConfig, num_envs: int = 1,
                 pools: tuple[np.ndarray, np.ndarray] | None = None,
                 lifelong: bool = False, has_tasks: bool = False) -> None:
        self.config = config
        grid = config.grid
        e, n, c = int(num_envs), config.num_agents, grid.num_cells
        self.num_envs, self.num_agents, self.num_cells = e, n, c
        self.neighbors = grid.neighbors
        r = config.obs_radius
        # Same-typed, same-shaped arrays live in a few blocks, and the named arrays below are
        # views of them: the one-call step of the PettingZoo env passes the blocks (22
        # arguments instead of 41; numba unboxes every array argument of every call, about
        # 50 ns each). Pickling keeps the blocks and rebuilds the views (_bind_views).
        self.padded_shape = (grid.height + 2 * r, grid.width + 2 * r)
        self.padded_cells = self.padded_shape[0] * self.padded_shape[1]
        self.agent_i32 = np.zeros((len(_AGENT_I32), e, n), dtype=np.int32)
        self.agent_bool = np.zeros((len(_AGENT_BOOL), e, n), dtype=np.bool_)
        self.agent_i8 = np.zeros((len(_AGENT_I8), e, n), dtype=np.int8)
        self.cell_i32 = np.full((len(_CELL_I32), e, c), -1, dtype=np.int32)
        self.env_i32 = np.zeros((len(_ENV_I32), e), dtype=np.int32)
        self.env_bool = np.zeros((len(_ENV_BOOL), e), dtype=np.bool_)
        # row 0: the map padded by r cells of obstacle on every side (every observation row is
        # then one contiguous copy, see kernels.observe_kernel); rows 1..E: the agents
        self.pad_maps = np.zeros((1 + e, self.padded_cells), dtype=np.float32)
        self.pad_maps[0] = np.pad((~grid.passable).astype(np.float32), r,
                                  constant_values=1.0).reshape(-1)
        # Distance tables, padded like the other observation maps: uint16 when every finite
        # distance (< cells) stays more than 2r below the sentinel 65535 (the observation kernel
        # relies on that gap, see kernels._observe_row), which halves what it streams through.
        compact = c + 2 * r + 2 < np.iinfo(np.uint16).max
        self.table_dtype = np.uint16 if compact else np.int32
        self.table_unreachable = int(np.iinfo(np.uint16).max if compact else UNREACHABLE)
        #: ``(2, E*N, P)``: the row-major and the transposed tables (allocated by _ensure_tables)
        self.tables: np.ndarray | None = None
        self._bind_views()
        self.width = grid.width
        self.radius = config.obs_radius
        self.max_cycles = config.max_cycles
        self.weights = config.reward.weights()
        self.agent_mark[:] = -1
        self.window_at[:] = -1
        self.table_goal[:] = -1
        self.all_envs[:] = True
        self._bfs_scratch = np.empty(c, dtype=np.int32)
        size = 2 * r + 1
        self.windows = np.zeros((e * n, size * size), dtype=np.float32)
        self.geometry = kernels.cell_geometry(grid.height, grid.width, r)
        self.padded_width = grid.width + 2 * r
        # the window size as the length of a tuple: numba compiles the observation kernels once
        # per size with constant loop bounds (fully unrolled rows), and caches them
        self._window = (0,) * size
        self.rewards = np.zeros((e, n), dtype=np.float32)
        self.returns = np.zeros(e, dtype=np.float64)
        self.instances: list[Instance | None] = [None] * e
        # checkpoint sequences (one per agent until load() says otherwise)
        self.task_cells = np.zeros((e, n), dtype=np.int32)
        self.task_start = np.tile(np.arange(n, dtype=np.int64), (e, 1))
        self.task_len = np.ones((e, n), dtype=np.int32)
        self.task_cap = np.ones((e, n), dtype=np.int32)
        self.visits = np.zeros((e, n), dtype=np.int32)
        self.task_key = np.zeros(e, dtype=np.uint64)
        self.task_flags = np.zeros(e, dtype=np.int64)
        self.lifelong = bool(lifelong)
        self._tables_stale = True
        if pools is None:
            pools = (np.zeros(1, dtype=np.int32), np.zeros(1, dtype=np.int64))
        self.pool_cells, self.pool_offsets = pools
        self.generate = self.lifelong and self.pool_offsets.shape[0] > 1
        #: whether the step kernel runs the checkpoint rule (False: one goal per agent,
        #: one-shot; the kernel's specialisation without it is the old, faster one)
        self.has_tasks = bool(has_tasks or self.lifelong or self.pool_offsets.shape[0] > 1)

    # -- episodes -------------------------------------------------------------------------------
    def load(self, env_index: int, instance: Instance,
             sequences: tuple[np.ndarray, np.ndarray] | None = None, key: int = 0,
             count: int = 1) -> None:
        """Start env ``env_index``'s episode from ``instance`` (starts, first goals, tables).

        Checkpoints: ``sequences = (cells, offsets)`` (flat, explicit; agent ``i``'s first
        checkpoint must be ``instance.goals[i]``), else with a goal source ``count`` per agent
        (``instance.goals`` first, then generated from ``key``), else one per agent, the goal.
        """
        if self.distances is not None and instance._heuristics \
                and not np.array_equal(self.table_goal[env_index], instance.goals):
            self._load_tables(env_index, instance)  # already computed by validation: copy them
        self.window_at[env_index] = -1
        kernels.load_env_kernel(env_index, instance.starts, instance.goals, self.positions,
                                self.goals, self.active, self.at_goal, self.occupancy,
                                self.headings, self.step_count, self.num_on_goal,
                                self.returns)
        self._load_tasks(env_index, instance.goals, sequences, int(key), int(count))
        self.instances[env_index] = instance

    def _load_tasks(self, e: int, goals: np.ndarray, sequences: tuple | None, key: int,
                    count: int) -> None:
        n = self.num_agents
        self.task_key[e] = np.uint64(key)
        self.task_cursor[e] = 0
        self.visits[e] = 0
        self.task_flags[e] = 0
        self._tables_stale = True
        if sequences is not None:
            cells, offsets = sequences
            self._ensure_task_room(int(cells.shape[0]))
            self.task_cells[e, :cells.shape[0]] = cells
            self.task_start[e] = offsets[:-1]
            self.task_len[e] = np.diff(offsets)
            self.task_cap[e] = self.task_len[e]
            return
        if self.pool_offsets.shape[0] > 1:
            cap = max(tasks.GENERATED_CAPACITY, 2 * count)
            if self.lifelong:
                cap = max(cap, int(self.task_cap.max(initial=0)))
            self._ensure_task_room(n * cap)
            tasks.fill_generated_kernel(np.uint64(key), goals, count, cap, self.pool_cells,
                                        self.pool_offsets, self.task_cells[e])
            self.task_start[e] = np.arange(n, dtype=np.int64) * cap
            self.task_len[e] = count
            self.task_cap[e] = cap
            return
        self._ensure_task_room(n)
        self.task_cells[e, :n] = goals
        self.task_start[e] = np.arange(n, dtype=np.int64)
        self.task_len[e] = 1
        self.task_cap[e] = 1

    def _ensure_task_room(self, size: int) -> None:
        if self.task_cells.shape[1] < size:
            grown = np.zeros((self.num_envs, size), dtype=np.int32)
            grown[:, :self.task_cells.shape[1]] = self.task_cells
            self.task_cells = grown

    def _grow_tasks(self) -> None:
        """Double the per-agent capacity of the envs whose generated slices filled up."""
        for e in np.flatnonzero(self.task_flags & 1):
            n = self.num_agents
            cap = int(self.task_cap[e].max())
            new = 2 * cap
            self._ensure_task_room(n * new)
            old = self.task_cells[e, :n * cap].reshape(n, cap).copy()
            view = self.task_cells[e, :n * new].reshape(n, new)
            view[:, :cap] = old
            self.task_start[e] = np.arange(n, dtype=np.int64) * new
            self.task_cap[e] = new

    def task_state(self, env_index: int = 0):
        """The packed :class:`~mapf_env.envs.tasks.TaskState` of env ``env_index`` (copies)."""
        lengths = self.task_len[env_index].astype(np.int64)
        offsets = np.zeros(self.num_agents + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        starts = self.task_start[env_index]
        idx = np.repeat(starts - offsets[:-1], lengths) + np.arange(offsets[-1])
        return tasks.TaskState(cells=self.task_cells[env_index, idx].astype(np.int32),
                               offsets=offsets.astype(np.int32),
                               cursor=self.task_cursor[env_index].astype(np.int32))

    def clear_outputs(self, env_index: int | None = None) -> None:
        """Zero the last-step outputs (flags, rewards) of one env, or of all.

        :meth:`load` leaves them alone, so that an auto-resetting caller can still return the
        outputs of the step that ended the previous episode.
        """
        idx = slice(None) if env_index is None else env_index
        for arr in (self.invalid, self.collided, self.reached, self.rewards, self.terminated,
                    self.truncated, self.env_done):
            arr[idx] = 0

    def _load_tables(self, env_index: int, instance: Instance) -> None:
        grid = self.config.grid
        kernels.load_tables_kernel(instance.heuristics(), grid.height, grid.width, self.radius,
                                   self.table_unreachable, self._dist_rows, self._dist_cols,
                                   env_index * self.num_agents)
        self.table_goal[env_index] = instance.goals

    def _ensure_tables(self) -> None:
        """Allocate the padded distance tables (first observation); rows fill lazily."""
        if self.distances is not None:
            return
        e, n, p = self.num_envs, self.num_agents, self.padded_cells
        self.tables = np.full((2, e * n, p), self.table_unreachable, dtype=self.table_dtype)
        self._bind_views()
        self.table_goal[:] = -1
        self._tables_stale = True
        for k, inst in enumerate(self.instances):
            if inst is not None and inst._heuristics:
                self._load_tables(k, inst)

    # -- dynamics -------------------------------------------------------------------------------
    def step(self, actions: np.ndarray, env_mask: np.ndarray | None = None) -> None:
        """Apply ``actions`` (``(E, N)`` int64) to the envs in ``env_mask`` (default all).

        Raises:
            InvalidActionError: an active agent's action is outside ``0..4`` (nothing changes).
        """
        mask = self.all_envs if env_mask is None else env_mask
        bad = kernels.step_kernel(
            self.neighbors, actions, self.positions, self.goals, self.active, self.at_goal,
            self.occupancy, self.claims, self.targets, self.flags, self.stack, self.invalid,
            self.collided, self.headings, self.rewards, self.reached, self.terminated,
            self.truncated, self.step_count, self.num_on_goal, self.returns, self.weights,
            self.config.remove_on_goal, self.max_cycles, mask, self.env_done,
            self._task_args() if self.has_tasks else None)
        if bad >= 0:
            self._bad_action(actions, bad)
        if self.has_tasks and self.task_flags.any():
            if (self.task_flags & 1).any():
                self._grow_tasks()
            self._tables_stale = True
            self.task_flags[:] = 0

    def _task_args(self) -> tuple | None:
        if not self.has_tasks:
            return None
        return (self.task_cells, self.task_start, self.task_len, self.task_cap, self.task_cursor,
                self.visits, self.task_key, self.pool_cells, self.pool_offsets, self.generate,
                self.lifelong, self.task_flags)

    def step_observe(self, actions: np.ndarray, env_mask: np.ndarray, obs_out: np.ndarray,
                     mask_out: np.ndarray) -> bool:
        """:meth:`step`, then :meth:`observe` (live rows of all envs) and :meth:`action_masks`.

        Returns False, having observed nothing, when an episode ended or an agent was removed
        in the step (the caller finishes those rows first). One kernel call in all.
        """
        if self.has_tasks:   # goals may change inside the step: observe after refreshing
            self.step(actions, env_mask)
            if self.env_done.any() or (self.config.remove_on_goal and self.reached.any()):
                return False
            self.observe(obs_out)
            self.action_masks(mask_out)
            return True
        if self._tables_stale:
            self._refresh_tables()
        code = kernels.step_observe_kernel(
            self.neighbors, actions, self.positions, self.goals, self.active, self.at_goal,
            self.occupancy, self.claims, self.targets, self.flags, self.stack, self.invalid,
            self.collided, self.headings, self.rewards, self.reached, self.terminated,
            self.truncated, self.step_count, self.num_on_goal, self.returns, self.weights,
            self.config.remove_on_goal, self.max_cycles, env_mask, self.env_done,
            self.blocked_pad, self.agent_grid, self.agent_mark,
            self._dist_rows, self._dist_cols, self.geometry, self.padded_width, self.windows,
            self.window_at, self._window, self.all_envs, obs_out.reshape(obs_out.shape[0], -1),
            mask_out)
        if code >= 0:
            self._bad_action(actions, code)
        return code == -1

    def single_step_args(self, actions: np.ndarray, cell_pattern: np.ndarray,
                         info_keys: np.ndarray) -> tuple:
        """The arguments of :func:`kernels.single_step_kernel` after ``obs_out, max_cycles``
        (env 0 of a world of one env, one goal per agent; the distance tables allocated and
        current). They stay valid while the goals do not change (``_tables_stale`` stays
        False: a reset sets it) and ``args[13] is self.tables`` (the tables were allocated
        after)."""
        assert self.num_envs == 1 and not self.has_tasks
        if self._tables_stale:
            self._refresh_tables()
        return (self.neighbors, actions, self.agent_i32, self.agent_bool, self.agent_i8,
                self.cell_i32, self.env_i32, self.env_bool, self.rewards, self.returns,
                self.weights, self.config.remove_on_goal, self.pad_maps, self.tables,
                self.geometry, self.padded_width, self.windows, self._window, cell_pattern,
                info_keys)

    def _bad_action(self, actions: np.ndarray, row: int) -> None:
        e, i = divmod(row, self.num_agents)
        raise InvalidActionError(
            f"expected an action in 0..{NUM_ACTIONS - 1} (wait, up, down, left, right), "
            f"found {int(actions[e, i])} for agent {i}" + (f" of env {e}" if self.num_envs > 1
                                                          else ""))

    def observe(self, out: np.ndarray, rows: np.ndarray | None = None,
                env_mask: np.ndarray | None = None, zero_others: bool = True) -> np.ndarray:
        """Fill ``out`` (``(E*N, 4, S, S)`` float32) for ``rows`` (``(E, N)`` bool; default: live).

        Only envs in ``env_mask`` (default all) are written; other rows of those envs are zeroed
        when ``zero_others``, else kept.
        """
        if self._tables_stale:
            self._refresh_tables()
        kernels.observe_kernel(self.blocked_pad, self.agent_grid, self.agent_mark,
                               self._dist_rows, self._dist_cols, self.geometry,
                               self.padded_width, self.positions, self.goals, self.active,
                               self.active if rows is None else rows, self.windows,
                               self.window_at, self._window,
                               self.all_envs if env_mask is None else env_mask, zero_others,
                               out.reshape(out.shape[0], -1))
        return out

    def _refresh_tables(self) -> None:
        """Allocate the padded tables if needed and bring them to the current goals (after a
        reset or a visit)."""
        self._ensure_tables()
        grid = self.config.grid
        kernels.refresh_tables(self.goals, self.neighbors, self.table_goal, self._bfs_scratch,
                               grid.height, grid.width, self.radius, self.table_unreachable,
                               self._dist_rows, self._dist_cols, self.window_at)
        self._tables_stale = False

    def action_masks(self, out: np.ndarray) -> np.ndarray:
        """Fill ``out`` (``(E*N, 5)`` int8) with the wall-only action masks."""
        kernels.action_mask_kernel(self.neighbors, self.positions, self.active, out)
        return out

    # -- the blocks' views and pickling -----------------------------------------------------------
    def _bind_views(self) -> None:
        """Name the views of the blocks (the attributes of the class docstring)."""
        for block, names in _BLOCKS.items():
            arr = getattr(self, block)
            for k, name in enumerate(names):
                setattr(self, name, arr[k])
        self.stack = self.agent_i32[_AGENT_I32.index("_stack_row"), 0]   # (N,) scratch
        self.blocked_pad = self.pad_maps[0]
        self.agent_grid = self.pad_maps[1:]
        e, n = self.num_envs, self.num_agents
        if self.tables is None:
            self.distances = self.distances_t = None
            self._dist_rows = self._dist_cols = np.zeros((0, 0), dtype=self.table_dtype)
        else:
            self._dist_rows, self._dist_cols = self.tables[0], self.tables[1]
            self.distances = self._dist_rows.reshape(e, n, -1)
            self.distances_t = self._dist_cols.reshape(e, n, -1)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for name in _VIEW_NAMES:   # views: pickle would copy them apart from their blocks
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict) -> None:
        if "agent_i32" not in state:
            raise TypeError("this MAPFWorld was pickled by an older version (separate arrays, "
                            "no blocks); rebuild the env instead")
        self.__dict__.update(state)
        self._bind_views()

    # -- views ----------------------------------------------------------------------------------
    def current_instance(self, env_index: int, agents: np.ndarray | None = None,
                         name: str | None = None) -> Instance:
        """The state of env ``env_index`` as an Instance: current positions -> goals."""
        idx = slice(None) if agents is None else agents
        base = self.instances[env_index]
        label = name if name is not None else (
            f"{base.name if base is not None else 'episode'}@t={int(self.step_count[env_index])}")
        # the step rule keeps positions distinct and goals reachable: no re-validation per step
        return Instance.trusted(self.config.grid, self.positions[env_index, idx],
                                self.goals[env_index, idx], name=label)
