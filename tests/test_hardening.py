"""Regression tests for misuse that used to break the core (one per item of the
hardening list, named after it)."""
from __future__ import annotations

import threading
import warnings

import numpy as np
import pytest

import cdpr_env
from cdpr_env._core import InvalidParameterError, UnknownParameterError
from cdpr_env.env import CableRobotEnv, CableRobotEnvV1
from cdpr_env.vector import CableRobotVectorEnv, CableRobotVectorEnvV1


def test_item4_actions_are_copied_before_the_workers_run():
    """Another thread writing NaN into the caller's action array during step
    must not get NaN past the check: the core steps on its own copy."""
    n = 64
    venv = CableRobotVectorEnv(n, task="case_b", episode_seconds=2.0, num_threads=2)
    venv.reset(seed=0)
    actions = np.zeros((n, 5))
    stop = threading.Event()

    def scribble():
        while not stop.is_set():
            actions[:] = np.nan
            actions[:] = 0.0

    bad = 0
    t = threading.Thread(target=scribble)
    t.start()
    try:
        for _ in range(200):
            try:
                obs, r, *_ = venv.step(actions)
            except InvalidParameterError:
                continue  # the check saw the NaN: refused, nothing moved
            bad += int(not (np.all(np.isfinite(obs)) and np.all(np.isfinite(r))))
    finally:
        stop.set()
        t.join()
    assert bad == 0


@pytest.mark.parametrize("make", [
    lambda: CableRobotVectorEnv(3, task="random", randomize_plant=True, episode_seconds=0.2),
    lambda: CableRobotEnv(task="random", randomize_plant=True, episode_seconds=0.2),
], ids=["vector", "single"])
def test_item5_refused_reset_leaves_the_random_streams(make):
    clean, refused = make(), make()
    clean.reset(seed=7)
    refused.reset(seed=7)
    with pytest.raises(InvalidParameterError, match="plant.m"):
        refused.reset(options={"plant": {"plant.m": -1.0}})
    for _ in range(3):
        a, _ = clean.reset()
        b, _ = refused.reset()
        np.testing.assert_array_equal(a, b)


def test_item5_sb3_adapter_refused_reset_leaves_the_streams():
    from cdpr_env.sb3 import CableRobotSB3VecEnv

    clean, refused = (CableRobotSB3VecEnv(2, task="random", randomize_plant=True,
                                          episode_seconds=0.2) for _ in range(2))
    for v in (clean, refused):
        v.seed(5)
        v.reset()
    refused.set_options({"plant": {"plant.m": -1.0}})
    with pytest.raises(InvalidParameterError):
        refused.reset()
    refused.set_options({})
    np.testing.assert_array_equal(clean.reset(), refused.reset())


def test_item6_reset_options_take_plant_settings_only():
    env = CableRobotEnv()
    for name in ("sim.control_dt", "ctrl.Kv", "model.m", "init.min_tension"):
        with pytest.raises(InvalidParameterError, match="options.plant"):
            env.reset(seed=0, options={"plant": {name: 3e-3}})
    venv = CableRobotVectorEnv(2)
    with pytest.raises(InvalidParameterError, match="options.plant"):
        venv.reset(seed=0, options={"plant": {"sim.control_dt": 3e-3}})
    obs, _ = env.reset(seed=0, options={"plant": {"plant.m": 2.5}})  # still usable
    assert np.all(np.isfinite(obs))


@pytest.mark.parametrize("name,params,field", [
    ("circle", {"period": 5e-324}, "trajectory.period"),
    ("circle", {"radius": 1e308}, "trajectory.radius"),
    ("lissajous", {"freq": 1e308}, "trajectory.freq"),
    ("lissajous", {"amp": [0.1, 0.1, np.inf]}, "trajectory.amp"),
    ("minjerk", {"duration": 1e-9}, "trajectory.duration"),
    ("setpoint", {"pose": 1e9}, "trajectory.pose"),
])
def test_item9_extreme_reference_parameters_are_refused(name, params, field):
    with pytest.raises(InvalidParameterError, match=field):
        cdpr_env.simulate(None, trajectory=name, trajectory_params=params, duration=0.1)
    env = CableRobotEnvV1(episode_seconds=1.0)
    with pytest.raises(InvalidParameterError, match=field):
        env.reset(seed=0, options={"trajectory": {"name": name, **params}})


def test_item9_observation_noise_is_bounded():
    with pytest.raises(InvalidParameterError, match="obs_noise"):
        CableRobotEnv(obs_noise=1e308)
    with pytest.raises(InvalidParameterError, match="obs_noise"):
        CableRobotVectorEnvV1(2, obs_noise=2.0)
    env = CableRobotEnvV1(obs_noise=1.0, episode_seconds=0.5)
    env.reset(seed=0)
    for _ in range(25):
        obs, r, *_ = env.step(np.zeros(5, np.float32))
        assert np.all(np.isfinite(obs)) and np.isfinite(r)


def test_item10_unknown_trajectory_parameters_are_refused():
    with pytest.raises(UnknownParameterError, match="trajectory.radus"):
        cdpr_env.simulate(None, trajectory="circle", trajectory_params={"radus": 0.1}, duration=0.1)
    with pytest.raises(UnknownParameterError, match="centre, radius, period, phase"):
        CableRobotEnv().reset(seed=0, options={"trajectory": {"name": "circle", "radus": 0.1}})
    with pytest.raises(UnknownParameterError, match="takes no parameters"):
        cdpr_env.simulate(None, trajectory="case_a", trajectory_params={"radius": 0.1}, duration=0.1)
    r = cdpr_env.simulate(None, trajectory="circle", trajectory_params={"radius": 0.1}, duration=0.1)
    assert not r.diverged


def test_item1_overlong_duration_is_refused_not_aborted():
    import subprocess
    import sys

    with pytest.raises(InvalidParameterError, match="duration.*at most"):
        cdpr_env.simulate("A", duration=1e6)
    out = subprocess.run([sys.executable, "-m", "cdpr_env.cli", "simulate", "--case", "A",
                          "--duration", "5e5"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "duration" in out.stderr


@pytest.mark.parametrize("num_envs", [2, 64])
def test_item3_forked_child_gets_a_working_vector_env(num_envs):
    import multiprocessing as mp

    venv = CableRobotVectorEnv(num_envs, task="case_b", episode_seconds=1.0, num_threads=2)
    venv.reset(seed=0)
    venv.step(np.zeros((num_envs, 5)))  # the parent's pool is up and running
    ctx = mp.get_context("fork")
    q = ctx.Queue()

    def child():
        obs, _ = venv.reset(seed=1)
        for _ in range(5):
            obs, *_ = venv.step(np.zeros((num_envs, 5)))
        q.put(float(np.abs(obs).sum()))

    p = ctx.Process(target=child)
    with warnings.catch_warnings():
        # Python 3.12+ warns that forking a multi-threaded process may deadlock:
        # that is the situation under test.
        warnings.simplefilter("ignore", DeprecationWarning)
        p.start()
    p.join(timeout=60)
    if p.is_alive():
        p.kill()
        pytest.fail("the forked child hung in the vector env")
    assert p.exitcode == 0 and np.isfinite(q.get(timeout=5))
    # The parent's env is unaffected, and matches a fresh run of the same seed.
    ref = CableRobotVectorEnv(num_envs, task="case_b", episode_seconds=1.0, num_threads=2)
    a, _ = venv.reset(seed=1)
    b, _ = ref.reset(seed=1)
    np.testing.assert_array_equal(a, b)


def test_item12_unpickling_validates_the_restored_state():
    import pickle

    from cdpr_env import _core

    env = CableRobotEnvV1(episode_seconds=1.0)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.full(5, 0.3, np.float32))
    data = pickle.dumps(env.unwrapped._core)
    clone = pickle.loads(data)  # a good pickle restores exactly
    np.testing.assert_array_equal(clone.state(), env.state())
    raw = pickle.loads(data).__reduce__()[1][0]
    rng = np.random.default_rng(0)
    outcomes = {"ok": 0, "refused": 0}
    for _ in range(300):
        b = bytearray(raw)
        for i in rng.integers(0, len(b), size=int(rng.integers(1, 4))):
            b[i] = int(rng.integers(0, 256))
        try:
            e = _core._env_from_bytes(bytes(b))
        except cdpr_env.CdprError:
            outcomes["refused"] += 1
            continue
        outcomes["ok"] += 1
        for _ in range(3):
            obs, r, term, trunc, info = e.step(np.zeros(5))
            assert np.all(np.isfinite(obs)) and np.isfinite(r)
            if term or trunc:
                break
    assert outcomes["refused"] > 0, outcomes


def test_item7_cost_of_a_run_is_bounded():
    with pytest.raises(InvalidParameterError, match="plant.K.*RK4 steps"):
        CableRobotEnv(stiffness=1e16)
    with pytest.raises(InvalidParameterError, match="plant.K"):
        cdpr_env.simulate("A", stiffness=1e18, duration=0.1)
    with pytest.raises(InvalidParameterError, match="sim.dt"):
        cdpr_env.simulate("A", duration=0.1, settings={"sim.dt": 1e-9})
    with pytest.raises(InvalidParameterError, match="agent_dt"):
        CableRobotEnv(agent_dt=1000.0, episode_seconds=2000.0)
    r = cdpr_env.simulate("B", stiffness=1e7, duration=0.2)  # stiff, but affordable
    assert not r.diverged


def test_item8_cli_gives_one_line_and_valid_json(tmp_path):
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "cdpr_env.cli", "simulate", "--duration", "1",
                          "--set", "ctrl.Gamma=5e-324", "--json", str(tmp_path / "m.json")],
                         capture_output=True, text=True, timeout=120)
    assert "Traceback" not in out.stderr
    if out.returncode == 0:
        json.loads(out.stdout)
        json.loads((tmp_path / "m.json").read_text())
    else:
        assert out.returncode == 2 and out.stderr.count("\n") == 1


def test_item2_writer_keeps_links_fifos_and_the_umask(tmp_path):
    import os
    import stat

    from cdpr_env.io import write_json, write_text

    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    write_json(link, {"a": 1})
    assert link.is_symlink() and real.read_text().startswith("{")  # the target is written
    old = os.umask(0o027)
    try:
        write_text(tmp_path / "new.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "new.txt").stat().st_mode) == 0o640
    os.chmod(real, 0o604)
    write_json(real, {"b": 2})
    assert stat.S_IMODE(real.stat().st_mode) == 0o604  # an existing file keeps its mode
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []

    def read():
        with open(fifo) as f:
            got.append(f.read())

    reader = threading.Thread(target=read)
    reader.start()
    write_text(fifo, "through the pipe")
    reader.join(timeout=10)
    assert got == ["through the pipe"] and stat.S_ISFIFO(fifo.stat().st_mode)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_item14_close_releases_the_thread_pool():
    import gc
    import weakref

    from cdpr_env.sb3 import CableRobotSB3VecEnv

    venv = CableRobotVectorEnv(4, num_threads=2)
    venv.reset(seed=0)
    import sys

    core = venv._core
    venv.close()
    # Only this local still holds the Rust core (and its pool): close() let go.
    assert sys.getrefcount(core) == 2
    del core
    with pytest.raises(InvalidParameterError, match="closed"):
        venv.step(np.zeros((4, 5)))
    gc.disable()
    try:
        sb3 = CableRobotSB3VecEnv(2)
        ref = weakref.ref(sb3)
        del sb3
        assert ref() is None  # no reference cycle: freed without the collector
    finally:
        gc.enable()


def test_item13_concurrent_use_is_a_typed_error():
    venv = CableRobotVectorEnv(256, task="case_b", num_threads=2)
    venv.reset(seed=0)
    errors = []

    def run():
        for _ in range(100):
            try:
                venv.step(np.zeros((256, 5)))
            except Exception as exc:  # noqa: BLE001 - the type is what is tested
                errors.append(exc)

    threads = [threading.Thread(target=run) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(isinstance(e, cdpr_env.ConcurrentUseError) for e in errors), errors[:1]
    assert issubclass(cdpr_env.ConcurrentUseError, cdpr_env.CdprError)
    obs, *_ = venv.step(np.zeros((256, 5)))  # still usable
    assert np.all(np.isfinite(obs))


def test_item7_ctrl_c_stops_a_long_simulation(monkeypatch, capsys):
    import os
    import signal
    import time

    # In process: SIGINT half a second into a run of several seconds.
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    t0 = time.perf_counter()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        cdpr_env.simulate("A", duration=3900, stiffness=1e6)
    elapsed = time.perf_counter() - t0
    timer.join()
    full = cdpr_env.simulate("A", duration=390, stiffness=1e6).wall_s * 10
    assert elapsed < 0.5 * full, (elapsed, full)
    # The command line turns it into one line and exit status 130.
    from cdpr_env import cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("cdpr_env.simulation.simulate", interrupted)
    assert cli.main(["simulate", "--duration", "1"]) == 130
    assert capsys.readouterr().err.strip() == "cdpr-sim: interrupted"


def test_item11_interrupted_reproduction_keeps_the_previous_run(tmp_path, monkeypatch):
    from cdpr_env import plots, reproduce

    results = {"A/composite": cdpr_env.simulate("A", duration=0.5)}
    out = tmp_path / "results"
    first = reproduce.write_outputs(results, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    # Interrupted while drawing the figures (after the new CSVs exist).
    monkeypatch.setattr(plots, "PAPER_FIGURES", [("fig.png", "A/composite", boom)])
    results2 = {"A/composite": cdpr_env.simulate("A", duration=0.6)}
    with pytest.raises(KeyboardInterrupt):
        reproduce.write_outputs(results2, out)
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert after == before and first
    assert not [p for p in tmp_path.iterdir() if "staging" in p.name]


def test_item15_errors_are_typed_and_name_the_parameter():
    env = CableRobotEnv()
    with pytest.raises(InvalidParameterError, match="'plant.m'"):
        cdpr_env.simulate("A", duration=0.1, settings={"plant.m": "heavy"})
    with pytest.raises(InvalidParameterError, match="'plant.m'"):
        cdpr_env.simulate("A", duration=0.1, settings={"plant.m": None})
    with pytest.raises(InvalidParameterError, match="'plant.m'"):
        cdpr_env.simulate("A", duration=0.1, settings={"plant.m": 2 + 1j})
    with pytest.raises(InvalidParameterError, match="'settings'"):
        cdpr_env.simulate("A", duration=0.1, settings="plant.m=2")
    with pytest.raises(InvalidParameterError, match="'randomize_plant'"):
        CableRobotEnv(randomize_plant="False")
    with pytest.raises(InvalidParameterError, match="'action'"):
        env.reset(seed=0)
        env.step(np.zeros(5, complex))
    venv = CableRobotVectorEnv(2)
    with pytest.raises(InvalidParameterError, match="'seed'"):
        venv.reset(seed=3.0)
    with pytest.raises(InvalidParameterError, match="'actions'"):
        venv.reset(seed=0)
        venv.step(np.zeros((2, 5), complex))
    a, _ = env.reset(seed=np.int64(3))
    b, _ = CableRobotEnv().reset(seed=3)
    np.testing.assert_array_equal(a, b)
    va, _ = venv.reset(seed=np.int64(3))
    vb, _ = CableRobotVectorEnv(2).reset(seed=3)
    np.testing.assert_array_equal(va, vb)
    with pytest.raises(InvalidParameterError) as exc:
        cdpr_env.simulate("A", duration=0.1, settings={"sim.control_dt": 1e-300})
    assert len(str(exc.value)) < 200, str(exc.value)


def test_item7_ctrl_c_stops_a_long_batched_bench():
    """SIGINT during CoreBatch._bench (what cdpr-sim bench times) ends it
    with KeyboardInterrupt instead of waiting for the whole run."""
    import signal
    import threading
    import time

    from cdpr_env import _core

    b = _core.CoreBatch([0] * 64, _core.EnvConfig(), num_threads=1)
    timer = threading.Timer(0.3, lambda: signal.raise_signal(signal.SIGINT))
    t0 = time.perf_counter()
    timer.start()
    try:
        b._bench(1_000_000)  # minutes of work
        raise AssertionError("not interrupted")
    except KeyboardInterrupt:
        pass
    finally:
        timer.cancel()
    assert time.perf_counter() - t0 < 10.0


def test_item7_ctrl_c_stops_one_long_batched_step():
    """SIGINT inside one batched step (64 envs x 100 s agent steps: 6.4 million
    control periods, seconds of work) ends it within a fraction of a second;
    the env then asks for a reset, after which it is as new."""
    import signal
    import time

    venv = CableRobotVectorEnvV1(64, agent_dt=100.0, episode_seconds=200.0, num_threads=1)
    fresh, _ = venv.reset(seed=0)
    timer = threading.Timer(0.3, lambda: signal.raise_signal(signal.SIGINT))
    t0 = time.perf_counter()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            venv.step(np.zeros((64, 5), np.float32))
    finally:
        timer.cancel()
    assert time.perf_counter() - t0 < 2.0
    with pytest.raises(InvalidParameterError, match=r"reset\(\)"):
        venv.step(np.zeros((64, 5), np.float32))
    again, _ = venv.reset(seed=0)
    np.testing.assert_array_equal(again, fresh)
    venv.close()


def test_item15_reference_limits_print_short():
    with pytest.raises(InvalidParameterError) as e:
        cdpr_env.simulate(None, trajectory="circle", trajectory_params={"radius": 1e154})
    msg = str(e.value)
    assert "trajectory.radius" in msg and "2.2250738585072014e-308" in msg and len(msg) < 120, msg


def test_item7_v1_constructor_stiffness_is_used_or_refused():
    """CableRobotEnvV1(stiffness=K) with randomised plants used to draw K from
    stiffness_range and ignore the argument (1e16 was accepted)."""
    _, info = CableRobotEnvV1(stiffness=3e3).reset(seed=0)
    assert info["stiffness"] == 3e3
    _, drawn = CableRobotEnvV1().reset(seed=0)
    assert drawn["plant"]["plant.m"] == info["plant"]["plant.m"]   # the same plant draw
    with pytest.raises(InvalidParameterError, match="'stiffness'"):
        CableRobotEnvV1(stiffness=1e16)
    with pytest.raises(InvalidParameterError, match="RK4 steps"):
        CableRobotEnvV1(stiffness=1e16, certified=False).reset(seed=0)


@pytest.mark.parametrize("spatial", [False, True])
def test_a_pickled_residual_beyond_its_scale_is_refused(spatial):
    import struct

    from cdpr_env import _core
    from cdpr_env.spatial_env import SpatialCableRobotEnvV1

    # The residual scales (drum-side N m): 1 on the translations, 0.1 on the
    # rotations; an action of 0.375 there holds 0.0375 (in no other field).
    make, loads, n, rot = ((SpatialCableRobotEnvV1, _core._spatial_env_from_bytes, 6, 3) if spatial
                           else (CableRobotEnvV1, _core._env_from_bytes, 3, 1))
    env = make(action_mode="residual", episode_seconds=1.0)
    env.reset(seed=0)
    env.step(np.full(n, 0.375, np.float32))
    raw = env._core.__reduce__()[1][0]
    held = struct.pack("<d", 0.375 * 0.1)
    assert raw.count(held) == rot
    at = raw.index(held)

    def with_first(v: float) -> bytes:
        return raw[:at] + struct.pack("<d", v) + raw[at + 8:]

    ok = loads(with_first(-0.1))    # an action of -1: within the scale
    ok.step(np.zeros(n))
    for v in (np.nextafter(0.1, 1.0), 1e9, float("nan"), float("inf")):
        with pytest.raises(cdpr_env.CdprError, match="residual"):
            loads(with_first(float(v)))


@pytest.mark.parametrize("spatial", [False, True])
def test_pickles_of_another_build_are_refused_by_name(spatial):
    import pickle

    from cdpr_env import _core
    from cdpr_env.spatial_env import SpatialCableRobotEnvV1

    env = SpatialCableRobotEnvV1(episode_seconds=1.0) if spatial else CableRobotEnvV1(episode_seconds=1.0)
    env.reset(seed=0)
    raw = env._core.__reduce__()[1][0]
    loads = _core._spatial_env_from_bytes if spatial else _core._env_from_bytes
    tag = raw[:raw.index(b";") + 1]
    assert tag.startswith(f"cdpr_env {cdpr_env.__version__} ".encode())
    clone = pickle.loads(pickle.dumps(env))     # this build's pickle restores
    np.testing.assert_array_equal(clone._core.state(), env._core.state())
    # Bytes as a build without the tag (or with another layout) wrote them.
    for other in (raw[len(tag):], raw.replace(tag, tag.replace(b";", b"0;"), 1)):
        with pytest.raises(cdpr_env.CdprError, match="another version of cdpr_env"):
            loads(other)
