"""Same seed, same world: the Rust engine's own runs replayed through the environments.

``tests/fixtures/engine-trace/<case>/`` holds a run's ``run.toml``, the engine's trace of
every turn (``trace.csv``: episode, round, module, observation, action, moved) and its
``curve.csv``; a Rust test (``learning/src/trace.rs``) checks they are still what the
engine plays. Here the environments get the engine's actions and must show the same
turn order and observations, the same moves, and the engine's rewards exactly.
"""

import csv
import math
from pathlib import Path

import numpy as np
import pytest

import srmr

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    tomllib = pytest.importorskip("tomli")

FIXTURES = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "engine-trace"
CASES = sorted(p.name for p in FIXTURES.iterdir() if (p / "run.toml").is_file())


def load(case):
    d = FIXTURES / case
    with open(d / "run.toml", "rb") as f:
        cfg = tomllib.load(f)
    with open(d / "trace.csv") as f:
        turns = [tuple(int(v) for v in row) for row in list(csv.reader(f))[1:]]
    with open(d / "curve.csv") as f:
        curve = list(csv.DictReader(f))
    robot = cfg["robot"]
    options = dict(
        modules=robot.get("modules"),
        lattice=robot.get("lattice"),
        observation=cfg["observation"],
        actions=cfg.get("actions", "standard"),
        steps=cfg["steps"],
        seed=cfg["seed"],
    )
    return cfg, options, turns, curve


def episodes(turns):
    by = {}
    for t in turns:
        by.setdefault(t[0], []).append(t)
    return [by[e] for e in sorted(by)]


def test_there_are_cases():
    assert len(CASES) >= 4, CASES


@pytest.mark.parametrize("case", CASES)
def test_aec_env_replays_the_engine(case):
    cfg, options, turns, curve = load(case)
    e = srmr.raw_env(**options)
    n = e.world.modules
    assert len(curve) == cfg["episodes"]
    for k, ep in enumerate(episodes(turns)):
        e.reset(seed=cfg["seed"] if k == 0 else None)
        dx_sum, moves, failed = 0, 0, 0
        totals = {a: 0.0 for a in e.possible_agents}
        for episode, rnd, module, observation, action, moved in ep:
            agent = e.agent_selection
            assert agent == f"module_{module}", (case, episode, rnd)
            obs, reward, term, trunc, _ = e.last()
            totals[agent] += reward
            assert not (term or trunc)
            assert int(obs) == observation, (case, episode, rnd, module)
            e.step(action)
            info = e.infos[agent]
            assert info["moved"] == bool(moved), (case, episode, rnd, module)
            assert info["round"] == rnd
            dx_sum += info["dx"]
            moves += info["moved"]
            failed += info["failed"]
        # The episode is over: every agent truncated, each collects its last rewards.
        for agent in e.agent_iter():
            _, reward, term, trunc, _ = e.last()
            assert trunc and not term
            totals[agent] += reward
            e.step(None)
        row = curve[k]
        engine_reward = float(row["reward"])
        assert e.episode_reward == engine_reward, (case, k)
        assert dx_sum / n == engine_reward, (case, k)
        for a, total in totals.items():
            assert math.isclose(total, engine_reward, abs_tol=1e-9), (case, k, a)
        assert (moves, failed) == (int(row["moves"]), int(row["failed"])), (case, k)


@pytest.mark.parametrize("case", CASES)
def test_batch_turns_replay_the_engine(case):
    cfg, options, turns, curve = load(case)
    b = srmr.batch(1, **options)
    n = b.modules
    for k, ep in enumerate(episodes(turns)):
        b.reset(seed=cfg["seed"] if k == 0 else None)
        for _, _, module, observation, action, moved in ep:
            mods, obs = b.turns()
            assert (int(mods[0]), int(obs[0])) == (module, observation)
            _, mv = b.step_turn(np.array([action], dtype=np.int64))
            assert bool(mv[0]) == bool(moved)
        assert int(b.turns()[0][0]) == -1
        assert int(b.sum_x_delta()[0]) / n == float(curve[k]["reward"])
