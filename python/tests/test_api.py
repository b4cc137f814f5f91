"""PettingZoo's own test utilities, and the environments' behaviour."""

import math

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test

import srmr

CONFIGS = [
    dict(),
    dict(observation_type="cells"),
    dict(modules=9, steps=20, seed=3),
    dict(lattice="..X\n###\n###\nXXXXXX\n", steps=30, observation_type="cells"),  # moore3
    dict(modules=5, observation="vonneumann", actions="async11", steps=20),
    dict(modules=1, steps=10),
]


@pytest.mark.parametrize("cfg", CONFIGS)
def test_pettingzoo_api_test(cfg):
    api_test(srmr.env(**cfg), num_cycles=200)


@pytest.mark.parametrize("cfg", CONFIGS)
def test_pettingzoo_parallel_api_test(cfg):
    parallel_api_test(srmr.parallel_env(**cfg), num_cycles=200)


@pytest.mark.parametrize("cfg", CONFIGS[:4])
def test_pettingzoo_seed_tests(cfg):
    seed_test(lambda: srmr.env(**cfg), num_cycles=100)
    parallel_seed_test(lambda: srmr.parallel_env(**cfg), num_cycles=100)


def play_aec(e, policy):
    """Plays one episode of AEC env ``e`` (reset already done); the turns taken."""
    turns = []
    for agent in e.agent_iter():
        obs, _, term, trunc, _ = e.last()
        if term or trunc:
            e.step(None)
            continue
        a = policy(agent, obs)
        turns.append((agent, int(obs), a))
        e.step(a)
    return turns


def test_spaces_match_the_model():
    assert srmr.env().observation_space("module_0").n == 256
    assert srmr.env(lattice="###\nXXX\n").observation_space("module_0").n == 6561
    v = srmr.env(observation="vonneumann", actions="async11")
    assert v.observation_space("module_0").n == 16
    assert v.action_space("module_0").n == 11
    assert srmr.env().action_space("module_3").n == 9
    c = srmr.parallel_env(observation_type="cells")
    assert c.observation_space("module_0").shape == (8,)
    assert c.observation_space("module_0").dtype == np.int8
    c3 = srmr.parallel_env(lattice="###\nXXX\n", observation_type="cells")
    assert list(c3.observation_space("module_0").nvec) == [3] * 8
    cv = srmr.parallel_env(observation="vonneumann", observation_type="cells")
    assert cv.observation_space("module_0").shape == (4,)
    assert srmr.env(modules=20).possible_agents[-1] == "module_19"


def test_cells_decode_the_index():
    p = srmr.parallel_env(modules=6, observation_type="cells", seed=4)
    q = srmr.parallel_env(modules=6, seed=4)
    obs_c, _ = p.reset()
    obs_i, _ = q.reset()
    rng = np.random.default_rng(0)
    for _ in range(20):
        for a in p.possible_agents:
            o = int(obs_i[a])
            bits = [(o >> k) & 1 for k in range(8)]
            assert list(obs_c[a]) == bits
        acts = {a: int(rng.integers(9)) for a in p.possible_agents}
        obs_c, *_ = p.step(acts)
        obs_i, *_ = q.step(acts)
    # A 2x1 robot: module 0 at (0, 0) sees module 1 East (bit 2).
    e = srmr.raw_env(lattice="##\n", observation_type="cells")
    e.reset()
    assert list(e.observe("module_0")) == [0, 0, 1, 0, 0, 0, 0, 0]
    i = srmr.raw_env(lattice="##\n")
    i.reset()
    assert int(i.observe("module_0")) == 4 and int(i.observe("module_1")) == 64


def test_aec_turns_are_rounds_of_every_module_and_rewards_add_up():
    e = srmr.raw_env(modules=6, steps=40, seed=9)
    e.reset()
    rng = np.random.default_rng(1)
    total = {a: 0.0 for a in e.possible_agents}
    dx_sum = 0
    rounds = []
    cur = []
    for agent in e.agent_iter():
        _, r, term, trunc, info = e.last()
        total[agent] += r
        if term or trunc:
            e.step(None)
            continue
        cur.append(agent)
        if len(cur) == 6:
            rounds.append(cur)
            cur = []
        e.step(int(rng.integers(9)))
        dx_sum += e.infos[agent]["dx"]
        assert e.infos[agent]["moved"] or e.infos[agent]["dx"] == 0
    assert len(rounds) == 40
    assert all(sorted(r) == sorted(e.possible_agents) for r in rounds)
    assert len({tuple(r) for r in rounds}) > 1, "a fresh order each round"
    reward = e.episode_reward
    assert dx_sum / 6 == reward
    for a in e.possible_agents:
        assert math.isclose(total[a], reward, abs_tol=1e-9)


def test_parallel_rewards_are_the_centre_of_mass_moves():
    p = srmr.parallel_env(modules=6, steps=50, seed=2)
    p.reset()
    rng = np.random.default_rng(5)
    dx_total, rsum, failed = 0, 0.0, 0
    while p.agents:
        acts = {a: int(rng.integers(9)) for a in p.agents}
        _, rew, term, trunc, infos = p.step(acts)
        dx = sum(i["dx"] for i in infos.values())
        assert all(r == dx / 6 for r in rew.values())
        assert not any(term.values())
        dx_total += dx
        rsum += rew["module_0"]
        failed += sum(i["failed"] for i in infos.values())
        for a, i in infos.items():
            assert not (i["moved"] and i["failed"])
            if acts[a] == srmr.NOP:
                assert not i["moved"] and not i["failed"]
    assert all(trunc.values())
    assert dx_total == p.sum_x_delta
    assert dx_total / 6 == p.episode_reward
    assert math.isclose(rsum, p.episode_reward, abs_tol=1e-9)
    assert failed > 0
    with pytest.raises(RuntimeError):
        p.step(acts)


def test_one_module_parallel_and_aec_agree():
    # With one module the round-start observation is the turn's observation.
    p = srmr.parallel_env(modules=1, steps=30, seed=3)
    e = srmr.raw_env(modules=1, steps=30, seed=3)
    obs, _ = p.reset()
    e.reset()
    rng = np.random.default_rng(2)
    while p.agents:
        a = int(rng.integers(9))
        assert int(obs["module_0"]) == int(e.observe("module_0"))
        obs, *_ = p.step({"module_0": a})
        e.step(a)
    assert p.episode_reward == e.episode_reward


def test_seeds_and_episodes_follow_the_stream():
    def orders(e, episodes):
        out = []
        for k in range(episodes):
            e.reset(seed=7 if k == 0 else None)
            out.append([t[0] for t in play_aec(e, lambda a, o: srmr.NOP)])
        return out

    a = orders(srmr.raw_env(modules=4, steps=5), 3)
    b = orders(srmr.raw_env(modules=4, steps=5), 3)
    assert a == b
    assert a[0] != a[1], "the next episode goes on with the stream"
    c = srmr.raw_env(modules=4, steps=5, seed=7)
    c.reset()
    assert [t[0] for t in play_aec(c, lambda a, o: srmr.NOP)] == a[0]
    d = srmr.raw_env(modules=4, steps=5, seed=8)
    d.reset()
    assert [t[0] for t in play_aec(d, lambda a, o: srmr.NOP)] != a[0]


def test_ansi_render_is_the_lattice_text():
    text = "..X\n###\n###\nXXXXXX\n"
    e = srmr.raw_env(lattice=text, render_mode="ansi")
    e.reset()
    assert e.render() == "..X...\n###...\n###...\nXXXXXX\n"
    play_aec(e, lambda a, o: 2)  # everyone tries East
    after = e.render()
    assert after.count("#") == 6 and after.count("X") == 7
    again = srmr.raw_env(lattice=after)
    assert again.world.modules == 6


def test_rgb_render_is_the_projects_picture():
    p = srmr.parallel_env(modules=6, render_mode="rgb_array")
    p.reset()
    img = p.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    blue = np.all(img == [0, 114, 178], axis=2).sum()
    assert blue > 6 * 100, "six module squares"
    assert (img == 255).all(axis=2).mean() > 0.3
    # Mid-episode too (the frame of the lattice now, beside the start's centre of mass).
    for _ in range(2):
        p.step({a: 2 for a in p.agents})
    after = p.render()
    assert after.shape[2] == 3 and np.all(after == [0, 114, 178], axis=2).sum() > 6 * 100
    with pytest.warns(UserWarning, match="render_mode"):
        assert srmr.parallel_env().render() is None


def test_bad_options_are_named():
    with pytest.raises(ValueError, match="observation"):
        srmr.env(observation="moore9")
    with pytest.raises(ValueError, match="actions"):
        srmr.env(actions="twelve")
    with pytest.raises(ValueError, match="steps"):
        srmr.env(steps=0)
    with pytest.raises(ValueError, match=r"lattice:2:2"):
        srmr.env(lattice="##\n#a\n")
    with pytest.raises(ValueError, match="not face-connected"):
        srmr.env(lattice="#.#\n")
    with pytest.raises(ValueError, match="on a module"):
        srmr.env(modules=6, obstacles=[(0, 0)])
    with pytest.raises(ValueError, match="one of"):
        srmr.env(modules=6, lattice="##\n")
    with pytest.raises(ValueError, match="nowhere.txt"):
        srmr.env(lattice_file="nowhere.txt")
    with pytest.raises(ValueError, match="render_mode"):
        srmr.env(render_mode="film")
    e = srmr.raw_env()
    e.reset()
    with pytest.raises(ValueError, match="not in 0..9"):
        e.step(9)
    with pytest.raises(ValueError, match="not an integer"):
        e.step(1.5)
    p = srmr.parallel_env(modules=2)
    p.reset()
    with pytest.raises(ValueError, match="no action for module_1"):
        p.step({"module_0": 1})


def test_obstacles_option_and_moore3_default():
    e = srmr.raw_env(modules=6, obstacles=[(x, -1) for x in range(-2, 8)])
    assert e.world.observation == "moore3" and e.world.has_obstacles
    e.reset()
    # Module 0 of the 3x2 rectangle is at (0, 0): obstacles S, SW and SE (digit 2).
    o = int(e.observe("module_0"))
    digits = [(o // 3**k) % 3 for k in range(8)]
    assert digits == [1, 1, 1, 2, 2, 2, 0, 0]


def test_lattice_file(tmp_path):
    f = tmp_path / "robot.txt"
    f.write_text("###\n###\n")
    e = srmr.raw_env(lattice_file=f)
    assert e.world.modules == 6
    f.write_text("###\n#?#\n")
    with pytest.raises(ValueError, match=r"robot.txt:2:2"):
        srmr.raw_env(lattice_file=f)


def test_batch_steps_like_the_environments():
    b = srmr.batch(3, modules=6, steps=10, seed=4)
    obs = b.reset()
    assert obs.shape == (3, 6)
    envs = [srmr.parallel_env(modules=6, steps=10, seed=4 + i) for i in range(3)]
    firsts = [e.reset()[0] for e in envs]
    rng = np.random.default_rng(3)
    for i in range(3):
        assert [int(firsts[i][a]) for a in envs[i].possible_agents] == list(obs[i])
    done = False
    while not done:
        acts = rng.integers(0, 9, size=(3, 6))
        obs, dx, moved, done = b.step_round(acts)
        for i, e in enumerate(envs):
            o, rew, _, trunc, infos = e.step({a: int(acts[i, k]) for k, a in enumerate(e.possible_agents)})
            assert [int(o[a]) for a in e.possible_agents] == list(obs[i])
            assert [infos[a]["dx"] for a in e.possible_agents] == list(dx[i])
            assert rew["module_0"] == dx[i].sum() / 6
            assert all(trunc.values()) == done
    assert list(b.sum_x_delta()) == [e.sum_x_delta for e in envs]

    # Turn by turn: the AEC environment's order and observations.
    b = srmr.batch(2, modules=4, steps=6, seed=11)
    b.reset()
    aecs = [srmr.raw_env(modules=4, steps=6, seed=11 + i) for i in range(2)]
    for e in aecs:
        e.reset()
    while True:
        mods, obs = b.turns()
        if mods[0] < 0:
            assert (mods < 0).all()
            break
        acts = rng.integers(0, 9, size=2)
        for i, e in enumerate(aecs):
            assert e.agent_selection == f"module_{mods[i]}"
            assert int(e.observe(e.agent_selection)) == obs[i]
            e.step(int(acts[i]))
        dx, moved = b.step_turn(acts)
    assert list(b.sum_x_delta()) == [e.sum_x_delta for e in aecs]
    with pytest.raises(RuntimeError, match="over"):
        b.step_turn(acts)
    b2 = srmr.batch(2, modules=4)
    b2.reset()
    with pytest.raises(ValueError, match="3 actions for 2 worlds"):
        b2.step_turn(np.zeros(3, dtype=np.int64))


def test_parallel_round_cannot_start_mid_turns():
    w = srmr._core.World(modules=3, steps=2)
    w.reset()
    w.act(8)
    with pytest.raises(RuntimeError, match="under way"):
        w.step_round(np.zeros(3, dtype=np.int64))
