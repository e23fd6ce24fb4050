"""Policies that drive the env: experts (planners), random, and wrappers for any callable.

>>> from mapf_env.policies import ExpertPolicy
>>> policy = ExpertPolicy("pbs", replan="every_step", time_limit=60.0)   # doctest: +SKIP
"""

from mapf_env.policies.base import ActInfo, Policy, action_masks, policy_name, reset_policy
from mapf_env.policies.callable import CallablePolicy
from mapf_env.policies.expert import REPLAN_MODES, ExpertPolicy
from mapf_env.policies.factory import (
    load_model_policy,
    make_policy,
    parse_planner_spec,
    policy_choices,
)
from mapf_env.policies.pibt import PIBTPolicy
from mapf_env.policies.random import RandomPolicy

__all__ = [
    "REPLAN_MODES",
    "ActInfo",
    "CallablePolicy",
    "ExpertPolicy",
    "PIBTPolicy",
    "Policy",
    "RandomPolicy",
    "action_masks",
    "load_model_policy",
    "make_policy",
    "parse_planner_spec",
    "policy_choices",
    "policy_name",
    "reset_policy",
]
