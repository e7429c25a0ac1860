"""Bad input gives a typed ValueError naming the parameter; never a panic or NaN."""
import math
import re
import subprocess
import sys

import gymnasium as gym
import pytest

from cdpr_env import (
    CdprError,
    InvalidParameterError,
    SingularGeometryError,
    UnknownParameterError,
    simulate,
)


@pytest.mark.parametrize("name,value", [
    ("plant.m", -1.0), ("plant.m", math.nan), ("model.m", 0.0),
    ("plant.K", -5.0), ("plant.K", math.nan), ("plant.r", -0.01), ("plant.r", math.inf),
    ("sim.dt", -1e-4), ("sim.dt", math.nan), ("sim.control_dt", 0.0),
    ("plant.Iz", -0.1), ("ctrl.Gamma", 0.0), ("ctrl.eps", -1.0),
])
def test_invalid_values_name_the_parameter(name, value):
    with pytest.raises(InvalidParameterError, match=name.replace(".", r"\.")):
        simulate("A", "composite", duration=0.1, settings={name: value})


def test_nan_stiffness_argument():
    with pytest.raises(InvalidParameterError, match="plant.K"):
        simulate("A", "composite", duration=0.1, stiffness=math.nan)


def test_collinear_anchors_are_singular():
    with pytest.raises(SingularGeometryError, match="plant.anchors"):
        simulate("A", "composite", duration=0.1,
                 settings={"plant.anchors": [-1, 0, -0.3, 0, 0.3, 0, 1, 0]})
    with pytest.raises(SingularGeometryError, match="model.anchors"):
        simulate("A", "composite", duration=0.1, settings={"model.yA": 0.0})


@pytest.mark.parametrize("duration", [0.0, -1.0, math.nan, math.inf])
def test_bad_duration(duration):
    with pytest.raises(InvalidParameterError, match="duration"):
        simulate("A", "composite", duration=duration)


def test_unknown_names():
    with pytest.raises(UnknownParameterError, match="plant.mass"):
        simulate("A", "composite", duration=0.1, settings={"plant.mass": 1.0})
    with pytest.raises(UnknownParameterError, match="controller"):
        simulate("A", "lqr", duration=0.1)
    with pytest.raises(UnknownParameterError, match="case"):
        simulate("C", "composite", duration=0.1)
    with pytest.raises(UnknownParameterError, match="trajectory"):
        simulate(None, "composite", trajectory="spiral", duration=0.1)


def test_wrong_vector_length():
    with pytest.raises(InvalidParameterError, match="ctrl.Lambda"):
        simulate("A", "composite", duration=0.1, settings={"ctrl.Lambda": [1.0, 2.0]})


def test_errors_are_value_errors():
    with pytest.raises(ValueError):
        simulate("A", "composite", duration=0.1, settings={"plant.m": -1})
    assert issubclass(CdprError, ValueError)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "cdpr_env.cli", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args,needle", [
    (["simulate", "--set", "plant.m=-1", "--duration", "0.1"], "plant.m"),
    (["simulate", "--set", "plant.K=nan", "--duration", "0.1"], "plant.K"),
    (["simulate", "--set", "sim.dt=-1", "--duration", "0.1"], "sim.dt"),
    (["simulate", "--set", "nope=1"], "nope"),
    (["simulate", "--set", "plant.m"], "NAME=VALUE"),
    (["simulate", "--set", "plant.m=abc"], "plant.m"),
    (["simulate", "--duration", "0"], "duration"),
    (["simulate", "--set", "plant.yA=0", "--duration", "0.1"], "plant.anchors"),
    (["simulate", "--controller", "lqr"], "controller"),
    (["simulate", "--duration", "x"], "duration"),
])
def test_cli_errors_are_one_line(args, needle):
    p = _cli(*args)
    assert p.returncode != 0
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert needle in lines[0]
    assert "Traceback" not in p.stderr and "panicked" not in p.stderr


def test_a_suspended_robot_is_not_fully_constrained(tmp_path, capsys):
    # Every anchor on top: gravity is held by tensions in bounds, but the
    # cables all pull upwards and cannot resist every wrench.
    from cdpr_env import ROBOTS_DIR
    from cdpr_env.cli import main

    src = (ROBOTS_DIR / "kntu_planar.toml").read_text()
    top = "anchors = [[-1.1, 1.1], [1.1, 1.1], [0.5, 1.1], [-0.5, 1.1]]"
    hang = tmp_path / "hang.toml"
    hang.write_text(src.replace("anchors = [[-1.1, -1.1], [1.1, -1.1], [1.1, 1.1], [-1.1, 1.1]]", top))
    assert hang.read_text() != src
    with pytest.raises(SingularGeometryError, match=r"hang\.toml: true.*not in wrench closure"):
        simulate("A", robot=str(hang), duration=0.1)
    assert main(["simulate", "--robot", str(hang), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not in wrench closure" in err
    # The spatial robot's lower anchors raised to the top, by a setting: named by it.
    upper = [[-4.2, 3.15], [4.2, 3.15], [4.2, -3.15], [-4.2, -3.15]]
    anchors = [c for x, y in upper * 2 for c in (x, y, 5.0)]
    with pytest.raises(SingularGeometryError, match=r"'plant\.anchors'.*not in wrench closure"):
        simulate("S", robot="ipanema2", duration=0.1, settings={"plant.anchors": anchors})
    # The lower four back at z = 1: the true frame again, which runs.
    anchors[14::3] = [1.0] * 4
    assert simulate("S", robot="ipanema2", duration=0.1, settings={"plant.anchors": anchors}).diverged is None


def test_a_mass_or_inertia_too_small_to_invert_is_refused(tmp_path):
    # Positive and finite, but its inverse overflows: the env's first step
    # was NaN (a fuzz run found it with the nominal inertia at 5e-324).
    from cdpr_env import ROBOTS_DIR

    src = (ROBOTS_DIR / "ipanema2.toml").read_text()
    for old, new, name in [
        ("inertia = [1.0, 1.0, 1.0]", "inertia = [5e-324, 1.0, 1.0]", "inertia"),
        ("drum_inertia = 0.024", "drum_inertia = 5e-324", "drum_inertia"),
    ]:
        bad = tmp_path / "tiny.toml"
        bad.write_text(src.replace(old, new, 1))
        assert bad.read_text() != src
        where = rf"'{re.escape(str(bad))}: (true|nominal)\.{name}'"
        with pytest.raises(InvalidParameterError, match=where + ".*(finite inverse|invertible)"):
            simulate("S", robot=str(bad), duration=0.1)
        with pytest.raises(InvalidParameterError, match=where):
            gym.make("cdpr_env/CableRobot-v1", robot=str(bad))
    # A setting that does it is named by the setting.
    with pytest.raises(InvalidParameterError, match=r"'plant\.m'.*finite inverse"):
        simulate("S", robot="ipanema2", duration=0.1, settings={"plant.m": 5e-324})
