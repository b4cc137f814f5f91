"""srmr: the srmr-learn lattice robot as a PettingZoo environment.

A robot of lattice modules learns to walk East; each module is an agent that sees only
its neighbourhood. The world is the Rust ``world`` crate (its episode core, the one the
project's engine and world-server play), so the rules, the seeded turn order and the
reward are exactly the project's.

- ``srmr.env(...)``: AEC environment, the synchronous model exactly (turns in the world's
  seeded order, each module observing just before its turn).
- ``srmr.parallel_env(...)``: parallel environment, one round per step with every action
  chosen on the round's starting observations (see its docstring).
- ``srmr.env(execution="async", ...)``: the engine's asynchronous model (every module on
  its own clock) as an AEC environment.
- ``srmr.batch(num_envs, ...)``: many worlds stepped from numpy arrays.

Every environment pickles and deep-copies exactly (a copy steps on as its original), has
``state()`` / ``state_space`` (every module's cell) and renders as ``human`` (the text
picture printed), ``ansi`` or ``rgb_array``.

Options: ``modules`` | ``lattice`` | ``lattice_file``, ``obstacles``, ``observation``
(moore2 | moore3 | vonneumann), ``actions`` (standard | async11), ``steps``, ``seed``,
``observation_type`` (index | cells), ``execution`` (sync | async), ``period``,
``observation_delay``, ``render_mode`` (human | ansi | rgb_array).
"""

from ._core import action_name, cells_table
from ._env import (
    EXECUTIONS,
    NOP,
    OBSERVATION_TYPES,
    RENDER_MODES,
    batch,
    env,
    parallel_env,
    raw_env,
    world_options,
)

__all__ = [
    "EXECUTIONS",
    "NOP",
    "OBSERVATION_TYPES",
    "RENDER_MODES",
    "action_name",
    "batch",
    "cells_table",
    "env",
    "parallel_env",
    "raw_env",
    "world_options",
]
