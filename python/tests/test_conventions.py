"""The conventions MARL libraries rely on (issue 25): human rendering, pickling and deep
copies, the global state, vector environments (SuperSuit), asynchronous execution.

Each test names the convention it shows; python/README.md lists them.
"""

import copy
import functools
import pickle
import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, render_test, seed_test, state_test

import srmr

# Environments of every kind the package makes, as (name, constructor).
KINDS = [
    ("aec", lambda **kw: srmr.raw_env(**kw)),
    ("aec-wrapped", lambda **kw: srmr.env(**kw)),
    ("aec-async", lambda **kw: srmr.raw_env(execution="async", **kw)),
    ("aec-async11-holds", lambda **kw: srmr.raw_env(execution="async", actions="async11", **kw)),
    ("parallel", lambda **kw: srmr.parallel_env(**kw)),
]
KIND_IDS = [k for k, _ in KINDS]


# --- human rendering ------------------------------------------------------------------


@pytest.mark.parametrize("execution", ["sync", "async"])
def test_pettingzoo_render_test(execution, capsys):
    """PettingZoo's render_test: every mode of metadata["render_modes"], human first."""
    assert srmr.raw_env().metadata["render_modes"] == ["human", "ansi", "rgb_array"]
    fn = functools.partial(srmr.env, modules=6, execution=execution)
    render_test(fn, custom_tests={"ansi": lambda s: s.count("#") == 6})
    assert "#" in capsys.readouterr().out


def test_human_render_prints_the_lattice_under_a_caption(capsys):
    e = srmr.raw_env(lattice="..X\n##.\n##.\n", render_mode="human")
    e.reset()
    assert e.render() is None
    assert capsys.readouterr().out == "0/50 rounds, reward +0.000 cells East\n..X\n##.\n##.\n\n"
    for agent in list(e.agent_iter(12)):
        e.step(srmr.NOP if not e.truncations[agent] else None)
    e.render()
    out = capsys.readouterr().out
    assert out.startswith("3/50 rounds, reward +0.000 cells East\n"), out
    a = srmr.raw_env(modules=4, execution="async", render_mode="human")
    a.reset()
    a.render()
    assert capsys.readouterr().out.startswith(f"time {a.world.time:.2f}, reward")


# --- the global state -----------------------------------------------------------------


@pytest.mark.parametrize(
    "options",
    [
        dict(modules=6),
        dict(lattice="....\n##..\n##.X\n"),
        dict(modules=6, execution="async", actions="async11"),
    ],
    ids=["rectangle", "obstacles", "async"],
)
def test_pettingzoo_state_test_without_warnings(options):
    """PettingZoo's state_test, its warnings (state all zeros, infinite bounds, ...) as
    errors."""
    par = srmr.parallel_env(**options) if "execution" not in options else srmr.parallel_env()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        state_test(srmr.env(**options), par, num_cycles=120)


def test_state_is_the_modules_cells_and_its_bounds_are_exact():
    e = srmr.raw_env(lattice="....\n##..\n##.X\n", steps=3)
    assert e.state_space.shape == (8,)
    e.reset(seed=4)
    pos = e.world.positions()
    assert np.array_equal(e.state(), (pos - pos.min(axis=0)).reshape(-1))
    # Bounds: each coordinate within T = 3 of its start.
    assert np.array_equal(e.state_space.low, e.state() - 3)
    assert np.array_equal(e.state_space.high, e.state() + 3)
    rng = np.random.default_rng(0)
    for _ in range(20):
        e.reset()
        for agent in e.agent_iter():
            done = e.truncations[agent]
            e.step(None if done else int(rng.integers(8)))
            assert e.state() in e.state_space
    p = srmr.parallel_env(modules=6)
    p.reset()
    assert p.state() in p.state_space and p.state_space == srmr.raw_env(modules=6).state_space


# --- pickling and copies --------------------------------------------------------------


def _play(e, k, rng):
    """k actions (AEC) or rounds (parallel) of random actions drawn from rng, resetting
    (without a seed: the stream goes on) at each episode's end; what was seen."""
    seen = []
    if isinstance(e, srmr.parallel_env) or hasattr(e, "possible_agents") and not hasattr(
        e, "agent_selection"
    ):
        for _ in range(k):
            if not e.agents:
                seen.append(("reset", e.reset()))
                continue
            acts = {a: int(rng.integers(e.action_space(a).n)) for a in e.agents}
            seen.append(e.step(acts) + (e.state().tolist(),))
        return seen
    for _ in range(k):
        if not e.agents:
            e.reset()
            seen.append("reset")
            continue
        agent = e.agent_selection
        obs, r, term, trunc, info = e.last()
        a = None if term or trunc else int(rng.integers(e.action_space(agent).n))
        e.step(a)
        seen.append((agent, int(obs), r, term, trunc, dict(info), e.state().tolist(), a))
    return seen


def _compare(a, b):
    assert a == b or repr(a) == repr(b)


@pytest.mark.parametrize("kind", KIND_IDS)
@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_copy_steps_on_exactly_as_its_original(kind, how):
    """pickle.loads(pickle.dumps(env)) and copy.deepcopy(env), taken mid-episode (and
    before the first reset, and at an episode's end), step on identically to the original
    under the same actions: observations, rewards, infos, state, the turn order and
    clocks, through later episodes (the world's stream restored)."""
    make = dict(KINDS)[kind]
    dup = (lambda e: pickle.loads(pickle.dumps(e))) if how == "pickle" else copy.deepcopy
    for cut in [0, 1, 37, 300, 304]:
        e = make(modules=6, steps=10, seed=11)
        if cut:
            e.reset(seed=5)
            _play(e, cut, np.random.default_rng(cut))
        else:
            e.reset() if "parallel" not in kind else None
        c = dup(e)
        assert type(c) is type(e) and c.world is not e.world
        ra, rb = np.random.default_rng(99), np.random.default_rng(99)
        got_e, got_c = _play(e, 400, ra), _play(c, 400, rb)
        _compare(repr(got_e), repr(got_c))
        assert e.world.to_text() == c.world.to_text()
        assert e.world.episode_reward == c.world.episode_reward
        # The copy is its own: stepping it does not step the original.
        if c.agents:
            before = e.world.to_text(), e.world.time, e.world.rounds
            _play(c, 50, np.random.default_rng(1))
            assert (e.world.to_text(), e.world.time, e.world.rounds) == before


def test_a_copys_spaces_sample_as_the_originals():
    e = srmr.parallel_env(modules=3)
    e.reset(seed=1)
    for a in e.possible_agents:
        e.action_space(a).seed(7)
    c = pickle.loads(pickle.dumps(e))
    assert [e.action_space(a).sample() for a in e.possible_agents] == [
        c.action_space(a).sample() for a in c.possible_agents
    ]


def test_a_world_state_that_does_not_replay_is_refused():
    w = srmr.raw_env(modules=4).world
    w.reset(3)
    w.act(2)
    f, (state,) = w.__reduce__()
    ok = f(state)
    assert ok.to_text() == w.to_text()
    bad = list(state)
    bad[0] = 99
    with pytest.raises(ValueError, match="version 99"):
        f(tuple(bad))
    bad = list(state)
    bad[10] = bytes(state[10]) + b"\x00" * 400  # more actions than an episode has
    with pytest.raises(ValueError, match="more actions|does not replay"):
        f(tuple(bad))
    bad = list(state)
    bad[8] = b"\x01" * 3
    with pytest.raises(ValueError, match="does not decode"):
        f(tuple(bad))


# --- vector environments (SuperSuit) --------------------------------------------------

ss = pytest.importorskip("supersuit")


def _vec(num_envs, num_cpus, **options):
    v = ss.pettingzoo_env_to_vec_env_v1(srmr.parallel_env(**options))
    return ss.concat_vec_envs_v1(v, num_envs, num_cpus=num_cpus, base_class="gymnasium")


@pytest.mark.parametrize("num_cpus", [0, 2], ids=["in-process", "multiprocessing"])
def test_supersuit_concat_vec_envs_steps_each_copy_exactly(num_cpus):
    """concat_vec_envs_v1 over 3 copies (the road to Stable-Baselines3 and CleanRL):
    each copy steps exactly as a srmr.parallel_env reset with the seed SuperSuit gives
    it, through the vector env's automatic resets (its episodes go on with the stream).
    With num_cpus=2 the copies are pickled into 2 worker processes."""
    opts = dict(modules=6, steps=8, seed=1, observation_type="cells")
    vec = _vec(3, num_cpus, **opts)
    n = 6
    # SuperSuit's seeding: reset(seed=s) gives copy i seed s + i in one process; with
    # worker processes, worker p gets s + p and its j-th copy s + p + j (ceil(3 / 2) = 2
    # copies per worker: seeds s, s + 1, s + 1; copies 1 and 2 share a seed).
    seeds = [20, 21, 22] if num_cpus == 0 else [20, 21, 21]
    try:
        assert vec.num_envs == 3 * n
        obs, _ = vec.reset(seed=20)
        refs = [srmr.parallel_env(**opts) for _ in range(3)]
        ref_obs = [r.reset(seed=s)[0] for s, r in zip(seeds, refs)]
        rng = np.random.default_rng(0)
        for step in range(3 * 8 + 2):
            want = np.concatenate([[o[a] for a in refs[0].possible_agents] for o in ref_obs])
            assert np.array_equal(obs, want), step
            acts = rng.integers(9, size=3 * n)
            obs, rew, term, trunc, _ = vec.step(acts)
            ref_obs, ref_rew, ref_trunc = [], [], []
            for i, r in enumerate(refs):
                o, rw, _, tr, _ = r.step(
                    {a: int(acts[i * n + k]) for k, a in enumerate(r.possible_agents)}
                )
                ref_rew += [rw[a] for a in r.possible_agents]
                ref_trunc += [tr[a] for a in r.possible_agents]
                if not r.agents:
                    o, _ = r.reset()
                ref_obs.append(o)
            assert np.array_equal(rew, np.array(ref_rew, dtype=rew.dtype)), step
            assert list(trunc) == ref_trunc and not term.any(), step
    finally:
        vec.close()


# --- asynchronous execution -----------------------------------------------------------

ASYNC = [
    dict(modules=6),
    dict(modules=9, actions="async11", observation="vonneumann"),
    dict(lattice="....\n##..\n##.X\n", period=2.0, observation_delay=3.0),
    dict(modules=1, observation_delay=0.0),
]


@pytest.mark.parametrize("options", ASYNC, ids=["6", "async11", "obstacles-slow", "one"])
def test_async_env_passes_api_and_seed_tests(options):
    api_test(srmr.env(execution="async", **options), num_cycles=200)
    seed_test(functools.partial(srmr.env, execution="async", **options), num_cycles=200)


def test_async_episode_is_each_module_taking_its_t_actions():
    e = srmr.raw_env(modules=6, steps=7, execution="async", actions="async11")
    n = 6
    rng = np.random.default_rng(1)
    for episode in range(3):
        e.reset(seed=episode)
        taken = [0] * n
        times, dxs = [], 0
        totals = {a: 0.0 for a in e.possible_agents}
        for agent in e.agent_iter():
            obs, r, term, trunc, _ = e.last()
            totals[agent] += r
            if trunc:
                e.step(None)
                continue
            m = int(agent.split("_")[1])
            assert int(obs) == e.world.view(m)
            e.step(int(rng.integers(11)))
            info = e.infos[agent]
            assert info["round"] == taken[m]
            taken[m] += 1
            times.append(info["time"])
            dxs += info["dx"]
        assert taken == [7] * n
        assert times == sorted(times)  # actions come in time order
        assert dxs / n == e.episode_reward
        # Every agent's rewards add up to the robot's reward.
        for total in totals.values():
            assert abs(total - e.episode_reward) < 1e-9


def test_a_hold_puts_the_next_action_later():
    """A module's next tick comes one exponential wait (mean period 1) after its action,
    and it acts observation_delay (0.5) after the tick: 1.5 between actions on average.
    After HOLD4 the tick comes after 4 waits: 4.5."""

    def gaps(action_of_0):
        e = srmr.raw_env(modules=2, steps=20, execution="async", actions="async11")
        out = []
        for s in range(30):
            e.reset(seed=s)
            last = None
            for agent in e.agent_iter():
                if e.truncations[agent]:
                    e.step(None)
                    continue
                mine = agent == "module_0"
                e.step(action_of_0 if mine else srmr.NOP)
                if mine:
                    t = e.infos[agent]["time"]
                    if last is not None:
                        out.append(t - last)
                    last = t
        return float(np.mean(out))

    nop, hold4 = gaps(srmr.NOP), gaps(10)
    assert 1.3 < nop < 1.7, nop
    assert 4.0 < hold4 < 5.0, hold4


def test_async_is_not_offered_where_it_has_no_meaning():
    with pytest.raises(ValueError, match="parallel environment plays synchronous rounds"):
        srmr.parallel_env(execution="async")
    with pytest.raises(ValueError, match="batched API"):
        srmr.batch(2, execution="async")
    with pytest.raises(ValueError, match='execution "later"'):
        srmr.env(execution="later")
    with pytest.raises(ValueError, match="period"):
        srmr.env(execution="async", period=0)
    with pytest.raises(ValueError, match="observation_delay"):
        srmr.env(execution="async", observation_delay=-1)
