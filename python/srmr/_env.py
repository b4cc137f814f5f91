"""PettingZoo environments over the world crate's episode core (``srmr._core``).

Every rule (legality of a move, observations, the turn order, the reward) is the Rust
``world`` crate's, the same code the engine and the world-server play; this module only
shapes it into the PettingZoo API.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Iterable, Optional, Sequence, Tuple

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils import wrappers

from . import _core

OBSERVATION_TYPES = ("index", "cells")
RENDER_MODES = ["human", "ansi", "rgb_array"]
EXECUTIONS = ("sync", "async")
NOP = 8  # action index of NOP; 0..7 are the moves N NE E SE S SW W NW, 9/10 HOLD2/HOLD4


def world_options(
    modules: Optional[int] = None,
    lattice: Optional[str] = None,
    lattice_file: "Optional[str | os.PathLike[str]]" = None,
    obstacles: Iterable[Tuple[int, int]] = (),
    observation: Optional[str] = None,
    actions: str = "standard",
    steps: int = 50,
    seed: int = 1,
    execution: str = "sync",
    period: float = 1.0,
    observation_delay: float = 0.5,
) -> dict:
    """The keyword arguments of ``_core.World`` / ``_core.Batch`` for these options.

    The robot is ``modules`` (a compact rectangle, 3x2 for 6; the default is 6), or a
    lattice in the project's text format (``#`` module, ``X`` obstacle, ``.`` empty, last
    line y = 0) given as ``lattice`` text or read from ``lattice_file``; ``obstacles``
    adds obstacle cells ``(x, y)``. ``observation`` defaults to ``moore3`` when there are
    obstacles, ``moore2`` otherwise (as ``coordinator train`` chooses). ``execution``
    is ``sync`` (rounds in the world's turn order) or ``async`` (every module on its own
    clock: exponential waits of mean ``period``, each action ``observation_delay`` after
    the observation it was chosen on; the engine's ``[async]`` settings).
    """
    given = [x is not None for x in (modules, lattice, lattice_file)]
    if sum(given) > 1:
        raise ValueError("give one of modules, lattice or lattice_file")
    source = "lattice"
    if lattice_file is not None:
        source = os.fspath(lattice_file)
        try:
            with open(source, encoding="utf-8") as f:
                lattice = f.read()
        except OSError as e:
            raise ValueError(f"{source}: cannot read the lattice file: {e}") from e
    if modules is None and lattice is None:
        modules = 6
    if modules is not None:
        modules = _int(modules, "modules")
    obstacles = [(_int(x, "obstacle x"), _int(y, "obstacle y")) for x, y in obstacles]
    if observation is None:
        has_x = bool(obstacles) or (lattice is not None and "X" in lattice)
        observation = "moore3" if has_x else "moore2"
    return dict(
        modules=modules,
        lattice=lattice,
        source=source,
        obstacles=obstacles,
        observation=str(observation),
        actions=str(actions),
        steps=_int(steps, "steps"),
        seed=_seed(seed),
        execution=str(execution),
        period=_float(period, "period"),
        observation_delay=_float(observation_delay, "observation_delay"),
    )


def _int(v: Any, what: str) -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"{what}: {v!r} is not an integer")
    return int(v)


def _float(v: Any, what: str) -> float:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{what}: {v!r} is not a number")
    return float(v)


def _seed(seed: Any) -> int:
    s = _int(seed, "seed")
    if not 0 <= s < 2**64:
        raise ValueError(f"seed {s} is not in 0..2**64")
    return s


class _Lattice:
    """What both environments share: the world, the agents, the spaces, rendering."""

    metadata = {
        "name": "srmr_lattice_v0",
        "render_modes": RENDER_MODES,
        "render_fps": 8,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        modules: Optional[int] = None,
        lattice: Optional[str] = None,
        lattice_file=None,
        obstacles: Iterable[Tuple[int, int]] = (),
        observation: Optional[str] = None,
        actions: str = "standard",
        steps: int = 50,
        seed: int = 1,
        execution: str = "sync",
        period: float = 1.0,
        observation_delay: float = 0.5,
        observation_type: str = "index",
        render_mode: Optional[str] = None,
    ):
        options = dict(
            modules=modules,
            lattice=lattice,
            lattice_file=lattice_file,
            obstacles=obstacles,
            observation=observation,
            actions=actions,
            steps=steps,
            seed=seed,
            execution=execution,
            period=period,
            observation_delay=observation_delay,
        )
        if observation_type not in OBSERVATION_TYPES:
            raise ValueError(
                f"observation_type {observation_type!r}: expected one of {OBSERVATION_TYPES}"
            )
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode {render_mode!r}: expected one of {RENDER_MODES}")
        kw = world_options(**options)
        self._seed_first = kw["seed"]
        self.world = _core.World(**kw)
        self.render_mode = render_mode
        self.observation_type = observation_type
        n = self.world.modules
        self._n = n
        self.possible_agents = [f"module_{i}" for i in range(n)]
        self._ids = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents = []
        self._started = False
        count = self.world.observation_count
        self._table = None
        if observation_type == "index":
            space = lambda: spaces.Discrete(count)  # noqa: E731
        else:
            model = self.world.observation
            table = _core.cells_table(model)
            if model == "moore3":
                space = lambda: spaces.MultiDiscrete([3] * 8)  # noqa: E731
                table = table.astype(np.int64)
            else:
                width = table.shape[1]
                space = lambda: spaces.MultiBinary(width)  # noqa: E731
                table = table.astype(np.int8)
            table.flags.writeable = False
            self._table = table
        # One space object per agent, kept (PettingZoo's tests seed them one by one).
        self.observation_spaces = {a: space() for a in self.possible_agents}
        self._actions = np.zeros(n, dtype=np.int64)
        self.action_spaces = {
            a: spaces.Discrete(self.world.action_count) for a in self.possible_agents
        }
        # The global state: every module's cell (x, y) by id, relative to the lower-left
        # corner of the robot's start (the obstacles do not move: they are not in it). A
        # module moves at most one cell per action and takes T actions per episode, so
        # each coordinate stays within T of its start: the bounds are exact.
        start = self.world.positions().astype(np.int64)
        self._origin = start.min(axis=0)
        rel = start - self._origin
        t = self.world.steps
        self.state_space = spaces.Box(
            low=(rel - t).reshape(-1), high=(rel + t).reshape(-1), dtype=np.int64
        )

    def observation_space(self, agent: str) -> gymnasium.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.Space:
        return self.action_spaces[agent]

    def _begin(self, seed: Optional[int]) -> None:
        if seed is not None:
            self.world.reset(_seed(seed))
        elif not self._started:
            self.world.reset(self._seed_first)
        else:
            self.world.reset()
        self._started = True
        self.agents = list(self.possible_agents)

    def _decode(self, o: int):
        if self._table is None:
            return np.int64(o)
        return self._table[o].copy()

    def _obs(self, module: int):
        return self._decode(self.world.view(module))

    def _action(self, agent: str, action: Any) -> int:
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise ValueError(f"{agent}: action {action!r} is not an integer")
        a = int(action)
        if not 0 <= a < self.world.action_count:
            raise ValueError(
                f"{agent}: action {a} is not in 0..{self.world.action_count} "
                f"(the {self.world.actions} action set)"
            )
        return a

    def state(self) -> np.ndarray:
        """The robot's global state (for centralised critics): every module's cell by
        id, ``[x_0, y_0, x_1, y_1, ...]`` relative to the lower-left corner of the start's
        robot, int64, in ``state_space``. With the obstacles (fixed, ``world.obstacles()``)
        it is the whole lattice."""
        return (self.world.positions().astype(np.int64) - self._origin).reshape(-1)

    @property
    def episode_reward(self) -> float:
        """The episode's reward so far, computed as the engine computes it: (sum of the
        modules' x now - at the start) / n (``world::episode::reward``)."""
        return self.world.episode_reward

    @property
    def sum_x_delta(self) -> int:
        """The sum of the modules' x now minus at the episode's start (an integer)."""
        return self.world.sum_x_delta

    def _caption(self) -> str:
        w = self.world
        turn = w.current() if self._started else None
        if w.execution == "async":
            at = f"time {w.time:.2f}" if turn is not None else "episode over"
        else:
            done = turn[1] if turn is not None else w.rounds
            at = f"{done}/{w.steps} rounds"
        return f"{at}, reward {w.episode_reward:+.3f} cells East"

    def render(self):
        """``human``: prints the lattice's text picture (``#`` module, ``X`` obstacle,
        ``.`` empty, as ``ansi`` returns it) under a caption (the round, or the time of an
        asynchronous episode, and the reward so far) to the terminal, returns None;
        ``ansi``: the text; ``rgb_array``: the picture as an array."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() without a render_mode: pass render_mode='human', 'ansi' or 'rgb_array'"
            )
            return None
        if self.render_mode == "human":
            sys.stdout.write(f"{self._caption()}\n{self.world.to_text()}\n")
            sys.stdout.flush()
            return None
        if self.render_mode == "ansi":
            return self.world.to_text()
        return self.world.render_rgb()

    def close(self):
        pass


def _info(a: int, moved: bool, dx: int, rnd: int) -> dict:
    return {"moved": bool(moved), "failed": (not moved) and a < NOP, "dx": int(dx), "round": rnd}


class raw_env(_Lattice, AECEnv):
    """The synchronous model exactly (model.md section 4) as an AEC environment.

    Each round the world draws a fresh turn order from its seeded stream; the agents act
    in that order, each observing the lattice just before its own turn, as in the
    engine and the swarm. ``agent_selection`` is the module whose turn it is. After T
    rounds every agent is truncated (the episode's time limit).

    The reward of a turn is the mover's move along x divided by n, given to every agent:
    the centre of mass's eastward move, so an agent's rewards over an episode add up to
    the robot's reward (up to float rounding; ``episode_reward`` is the exact figure).

    With ``execution="async"`` it is the engine's asynchronous model instead (model.md
    section 4, ``coordinator train --execution async``): every module runs on its own
    clock (exponential waits of mean ``period`` from the world's stream), observes at
    each tick and acts ``observation_delay`` later on that observation, which modules
    acting in between may have made stale; ``agent_selection`` is the module whose action
    is due next, and ``observe`` gives what it saw at its tick. HOLD2 / HOLD4 (the eleven
    actions) put a module's next tick 2 or 4 waits later. The episode ends when every
    module has taken T actions; every agent is then truncated. ``infos``' ``round`` is
    the module's own action count (0-based) and ``time`` the action's time.
    """

    def __init__(self, **options):
        """The options of ``srmr.world_options``, ``observation_type`` and
        ``render_mode`` (see the package's README)."""
        super().__init__(**options)
        self._async = self.world.execution == "async"
        self.rewards = {}
        self._cumulative_rewards = {}
        self.terminations = {}
        self.truncations = {}
        self.infos = {}
        self.agent_selection = self.possible_agents[0]

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> None:
        """Starts an episode. With ``seed`` the world's turn-order stream starts anew from
        it; without, the first reset uses the constructor's seed and later ones go on with
        the stream (the engine's next episode). ``options`` is not used."""
        self._begin(seed)
        self._last_r = 0.0
        self.rewards = {a: 0.0 for a in self.agents}
        self._cumulative_rewards = {a: 0.0 for a in self.agents}
        self.terminations = {a: False for a in self.agents}
        self.truncations = {a: False for a in self.agents}
        self.infos = {a: {} for a in self.agents}
        self._select()

    def _select(self) -> None:
        turn = self.world.current()
        if turn is None:
            for a in self.agents:
                self.truncations[a] = True
            self._deads_step_first()
        else:
            self.agent_selection = self.possible_agents[turn[0]]

    def observe(self, agent: str):
        return self._obs(self._ids[agent])

    def step(self, action) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)  # clears the rewards
            self._last_r = 0.0
            return
        a = self._action(agent, action)
        rnd = self.world.current()[1]
        t = self.world.time
        self._cumulative_rewards[agent] = 0.0
        _, moved, dx = self.world.act(a)
        r = dx / self._n
        # Most turns move no module along x: when this turn's reward and the last one's
        # are both 0, the rewards stay all 0 and nothing accumulates (O(1), not O(n)).
        changed = r != 0.0 or self._last_r != 0.0
        if changed:
            for other in self.agents:
                self.rewards[other] = r
        self._last_r = r
        info = _info(a, moved, dx, rnd)
        if self._async:
            info["time"] = t
        self.infos[agent] = info
        self._select()
        if changed:
            self._accumulate_rewards()


class parallel_env(_Lattice, ParallelEnv):
    """One synchronous round per ``step``: all modules' actions given at once.

    Each module's action is applied at its turn in the world's seeded order, against the
    lattice as it is at that turn (earlier movers of the round may have changed it; a move
    no longer legal fails). The actions were chosen on the observations returned by the
    previous ``step`` (or ``reset``): the lattice at the round's start. That is *not* the
    engine's synchronous model, where a module observes just before its own turn; use
    ``srmr.env`` (AEC) for that. The two agree for one module, and differ more the more
    modules move per round.

    The reward of a round is the centre of mass's eastward move in it, (sum of the
    modules' moves along x) / n, the same for every agent. After T rounds every agent is
    truncated. Synchronous only (an asynchronous episode has no rounds: ``srmr.env``).
    """

    def __init__(self, **options):
        """The options of ``srmr.world_options`` (``execution="sync"`` only),
        ``observation_type`` and ``render_mode`` (see the package's README)."""
        if options.get("execution", "sync") != "sync":
            raise ValueError(
                f"execution {options['execution']!r}: the parallel environment plays "
                "synchronous rounds; for asynchronous execution use srmr.env(execution='async')"
            )
        super().__init__(**options)

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        """As ``srmr.env``'s reset; returns every module's observation and empty infos."""
        self._begin(seed)
        obs = {a: self._obs(i) for i, a in enumerate(self.possible_agents)}
        return obs, {a: {} for a in self.agents}

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("the episode is over: reset() the environment")
        acts = self._actions
        for i, agent in enumerate(self.possible_agents):
            try:
                acts[i] = self._action(agent, actions[agent])
            except KeyError:
                raise ValueError(f"no action for {agent}: a round needs every module's") from None
        rnd = self.world.rounds - 1
        moved, dx = self.world.step_round(acts)
        r = int(dx.sum()) / self._n
        done = self.world.current() is None
        names = self.possible_agents
        obs = {a: self._obs(i) for i, a in enumerate(names)}
        rewards = {a: r for a in names}
        terminations = {a: False for a in names}
        truncations = {a: done for a in names}
        infos = {a: _info(int(acts[i]), moved[i], dx[i], rnd) for i, a in enumerate(names)}
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos


def env(**kwargs) -> AECEnv:
    """The AEC environment (``raw_env``) behind PettingZoo's order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))


def batch(num_envs: int, **options) -> "_core.Batch":
    """``num_envs`` worlds of the same options (world i seeded ``seed + i``), stepped
    together from numpy arrays: ``step_round(actions[num_envs, n])`` plays one round in
    each (the parallel environment's model), ``turns()`` / ``step_turn(actions[num_envs])``
    one module's turn in each (the AEC environment's, the engine's model). Observations are
    indices; a round's reward in world i is ``dx[i].sum() / n``."""
    return _core.Batch(num_envs, _core.World(**world_options(**options)))
