"""Bad input gives a typed ValueError naming the parameter; never a panic or NaN."""
import math
import subprocess
import sys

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
