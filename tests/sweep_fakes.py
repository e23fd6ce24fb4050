"""Policies for the sweep tests that misbehave: hang, kill their process, raise (``py:`` specs)."""

from __future__ import annotations

import os
import time

from mapf_env.policies import RandomPolicy


class _Hang(RandomPolicy):
    def act(self, env, observations):
        time.sleep(3600)


class _Crash(RandomPolicy):
    def act(self, env, observations):
        os._exit(3)


class _Raise(RandomPolicy):
    def act(self, env, observations):
        raise RuntimeError("this policy always fails")


def hang():
    return _Hang(seed=0)


def crash():
    return _Crash(seed=0)


def boom():
    return _Raise(seed=0)
