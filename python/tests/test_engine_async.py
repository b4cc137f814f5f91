"""The engine's asynchronous runs replayed through ``srmr.env(execution="async")``.

``fixtures/engine-async/<case>/`` holds a run of the Rust engine in asynchronous execution
with the hand-coded policy (``run.toml``, ``curve.csv``; see its README). That policy is a
fixed table from observation to action (``agent/src/handcoded.rs``, written out again
below and checked against the engine's own synchronous trace), so the environment, given
the same actions for the same observations, must play the engine's episodes: the same
clock ticks from the world's stream, the same stale observations, the same moves. Every
episode's reward (``==``), moves and failed moves are compared.

What this cannot show: the engine records no per-action trace of an asynchronous episode
(``learning/src/trace.rs`` traces synchronous rounds only), and a learning policy's
actions come from the module streams through the learner's sampler; so the replay is of
a fixed policy's episodes, compared episode by episode, not action by action.
"""

import csv
from pathlib import Path

import numpy as np
import pytest

import srmr

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    tomllib = pytest.importorskip("tomli")

HERE = Path(__file__).resolve().parent
FIXTURES = HERE / "fixtures" / "engine-async"
CASES = sorted(p.name for p in FIXTURES.iterdir() if (p / "run.toml").is_file())
SYNC_TRACE = HERE.parents[1] / "tests" / "fixtures" / "engine-trace" / "handcoded9"

DIRS = ["N", "NE", "E", "SE", "S", "SW", "W", "NW"]
NOP = 8


def handcoded(cells):
    """The hand-coded rule (agent/src/handcoded.rs, first match): cells N NE E SE S SW W
    NW, 0 empty; solid is a module or an obstacle."""
    c = dict(zip(DIRS, cells))
    solid = lambda d: c[d] != 0  # noqa: E731
    empty = lambda d: c[d] == 0  # noqa: E731
    top = empty("N")
    if top and empty("E") and solid("S") and empty("SE"):
        return DIRS.index("SE")
    if top and empty("E") and solid("S") and solid("SE"):
        return DIRS.index("E")
    if empty("E") and empty("S") and solid("W") and solid("SW"):
        return DIRS.index("S")
    if (
        top
        and empty("W")
        and empty("S")
        and empty("SW")
        and empty("NW")
        and solid("E")
        and empty("NE")
    ):
        return DIRS.index("NE")
    return NOP


def policy(observation):
    return np.array([handcoded(row) for row in srmr.cells_table(observation)])


def test_the_rule_is_the_engines():
    """Every turn of the engine's synchronous hand-coded run took the rule's action."""
    table = policy("moore2")
    with open(SYNC_TRACE / "trace.csv") as f:
        rows = [tuple(int(v) for v in r) for r in list(csv.reader(f))[1:]]
    assert len(rows) > 1000
    assert {int(table[obs]) == action for _, _, _, obs, action, _ in rows} == {True}
    # ... and its choices are not all NOP.
    assert len({action for *_, action, _ in rows}) >= 4


def test_there_are_cases():
    assert len(CASES) >= 4, CASES


@pytest.mark.parametrize("case", CASES)
def test_async_env_replays_the_engines_episodes(case):
    d = FIXTURES / case
    with open(d / "run.toml", "rb") as f:
        cfg = tomllib.load(f)
    with open(d / "curve.csv") as f:
        curve = list(csv.DictReader(f))
    assert cfg["execution"] == "async" and cfg["algorithm"] == "handcoded"
    assert len(curve) == cfg["episodes"]
    clocks = cfg.get("async", {})
    robot = cfg["robot"]
    e = srmr.raw_env(
        modules=robot.get("modules"),
        lattice=robot.get("lattice"),
        observation=cfg["observation"],
        steps=cfg["steps"],
        seed=cfg["seed"],
        execution="async",
        period=clocks.get("period", 1.0),
        observation_delay=clocks.get("observation_delay", 0.5),
    )
    table = policy(cfg["observation"])
    n = e.world.modules
    rewards = set()
    for k, row in enumerate(curve):
        e.reset(seed=cfg["seed"] if k == 0 else None)
        moves = failed = actions = dx = 0
        for agent in e.agent_iter():
            obs, _, _, trunc, _ = e.last()
            if trunc:
                e.step(None)
                continue
            e.step(int(table[int(obs)]))
            info = e.infos[agent]
            moves += info["moved"]
            failed += info["failed"]
            dx += info["dx"]
            actions += 1
        assert actions == n * cfg["steps"]
        assert e.episode_reward == float(row["reward"]), (case, k)
        assert dx / n == float(row["reward"]), (case, k)
        assert (moves, failed) == (int(row["moves"]), int(row["failed"])), (case, k)
        rewards.add((moves, failed))
    # The episodes differ (the clocks differ from episode to episode).
    assert len(rewards) > 1
