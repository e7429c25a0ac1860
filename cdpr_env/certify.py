"""The certified gain set of ``CableRobot-v1`` (docs/certified_gains.md).

For each pair of ``Lambda`` and ``Kv`` multipliers on a grid over the action
box, the range of boundary-layer gains ``(k + rho) / eps`` (as a multiplier of
Table 1's) for which the linearised 1 kHz sampled-data loop holding the origin
is stable on every vertex of the plant box and at every stiffness of the
training range, first with the model's anchors equal to the plant's (the
cable-mode condition that sets the upper edge), then also with the plant's
anchors at the vertices of their +-10 % box around the model's (the kinematic
error, which makes the internal force and the fast term's stretch-rate
estimate push the platform: it raises the lower edge and removes the cells
with a small ``Lambda`` and a large ``Kv``). The table is generated into
``src/certified_table.rs``:

    python -m cdpr_env.certify --write     # regenerate
    python -m cdpr_env.certify --check     # recompute and compare (exit 1 if different)

On a spatial robot, or a planar robot file beyond the planar core, the same
analysis runs on the composite loop written once for every robot, holding
home (``src/spatial_certify.rs``, docs/spatial_env.md), over the vertices of
the robot file's ``[randomize]`` box at 5 stiffnesses of its range, and the
table goes into the file's ``[certified]`` section:

    python -m cdpr_env.certify --robot ipanema2 --write   # or a robot file's path
    python -m cdpr_env.certify --robot ipanema2 --check

The section records a digest of the file's sections it depends on beyond
its box (platform, gravity, home, limits, both bodies, ``[gains]``); an env
refuses a table whose digest is not the file's.
"""
from __future__ import annotations

import argparse
import itertools
import re
import sys
from pathlib import Path

import numpy as np

from cdpr_env import _core
from cdpr_env.env import V1_SETTINGS

#: Grid of action values (for ``a_Lambda`` and ``a_Kv``) at which the table is computed.
ACTION_GRID = np.linspace(-1.0, 1.0, 9)
#: Multiplier at action +-1 of ``Lambda`` and ``Kv`` (the env's ``gain_range``).
LAMBDA_RANGE, KV_RANGE = 3.0, 3.0
#: Boundary-layer gain multipliers scanned: ``1/16 * 2^(j/4)`` up to 16.
GAIN_GRID = (1.0 / 16.0, 16.0, 2.0 ** 0.25)
#: Stiffnesses (N/m) spanning the training range, log-spaced.
STIFFNESSES = (1e3, 3e3, 1e4, 3e4, 1e5)
#: Plant box: the paper's uncertainty ranges (the env's ``randomize_plant`` draws).
#: ``CableRobot-v1``'s internal-force floor ``t_min`` (N), which the analysis holds
#: at: the commanded tensions' minimum (the paper's is 5 N, see the env docstring).
T_MIN = V1_SETTINGS["ctrl.t_min"]
PLANT_BOX = {
    "plant.m": (2.0, 3.0),
    "plant.Iz": (0.02, 0.04),
    "plant.Im": (0.5, 0.7),
    "plant.xA": (1.8, 2.2),
    "plant.yA": (1.8, 2.2),
}


def vertex_configs() -> list[tuple[float, list[tuple[str, list[float]]]]]:
    """Every vertex of the plant box at every stiffness. The model's anchors are
    set to the plant's: a kinematic error enters the slow subsystem as part of
    the uncertainty ``Delta`` that the adaptive term bounds (eq. 42), not the
    fast one, and at a low gain it makes the hold drift out of the boundary layer
    (where law 9 raises rho) rather than vibrate."""
    names = list(PLANT_BOX)
    out = []
    for k in STIFFNESSES:
        for v in itertools.product(*PLANT_BOX.values()):
            s = dict(zip(names, v))
            s["model.xA"], s["model.yA"] = s["plant.xA"], s["plant.yA"]
            s["ctrl.t_min"] = T_MIN
            out.append((k, [(n, [x]) for n, x in s.items()]))
    return out


def anchor_error_configs() -> list[tuple[float, list[tuple[str, list[float]]]]]:
    """Every vertex of the plant box at every stiffness, the model's anchors at
    their nominal values: the plant's anchors are off by up to 10 % per axis."""
    names = list(PLANT_BOX)
    return [(k, [(n, [x]) for n, x in zip(names, v)] + [("ctrl.t_min", [T_MIN])])
            for k in STIFFNESSES for v in itertools.product(*PLANT_BOX.values())]


def gain_multipliers() -> np.ndarray:
    lo, hi, step = GAIN_GRID
    n = int(round(np.log(hi / lo) / np.log(step)))
    return lo * step ** np.arange(n + 1)


def _stable_everywhere(configs, m_lambda: float, m_kv: float, m: float) -> bool:
    return all(_core.hold_spectral_radius(k, s, m_lambda, m_kv, m) < 1.0 for k, s in configs)


def same_table(a, b) -> bool:
    """Two tables of grid multipliers name the same grid points."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=1e-12, atol=0.0))


def compute_table() -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``, each ``[i_lambda, i_kv]`` over ``ACTION_GRID``: the
    matched-anchor interval, narrowed to its longest run of grid multipliers
    that are also stable on every anchor-error vertex (``(0, 0)`` if none)."""
    pairs = [(LAMBDA_RANGE ** al, KV_RANGE ** ak) for al in ACTION_GRID for ak in ACTION_GRID]
    b = np.array(_core.gain_bounds(vertex_configs(), pairs, GAIN_GRID, 1.0))
    errs = anchor_error_configs()
    mults = gain_multipliers()
    out = np.zeros_like(b)
    for c, ((ml, mk), (lo, hi)) in enumerate(zip(pairs, b)):
        if hi == 0.0:
            continue
        inside = mults[(mults >= lo * (1 - 1e-9)) & (mults <= hi * (1 + 1e-9))]
        ok = [_stable_everywhere(errs, ml, mk, m) for m in inside]
        best, run = (0, 0), None
        for j, good in enumerate(ok + [False]):
            if good and run is None:
                run = j
            elif not good and run is not None:
                if j - run > best[1] - best[0]:
                    best = (run, j)
                run = None
        if best[1] > best[0]:
            out[c] = inside[best[0]], inside[best[1] - 1]
    n = len(ACTION_GRID)
    return out[:, 0].reshape(n, n), out[:, 1].reshape(n, n)


def rust_source(lo: np.ndarray, hi: np.ndarray) -> str:
    def rows(a):
        return "\n".join("    [" + ", ".join(repr(float(x)) for x in r) + "]," for r in a)

    n = len(ACTION_GRID)
    return (
        "//! Generated by `python -m cdpr_env.certify --write`; do not edit.\n"
        "//! Stable boundary-layer gain multipliers `[lo, hi]` at each grid pair of\n"
        "//! `(a_Lambda, a_Kv)` (docs/certified_gains.md).\n\n"
        f"pub const N: usize = {n};\n"
        f"/// Action values of the grid (both axes).\n"
        f"pub const GRID: [f64; N] = [{', '.join(repr(float(x)) for x in ACTION_GRID)}];\n"
        f"pub const LAMBDA_RANGE: f64 = {LAMBDA_RANGE:.1f};\n"
        f"pub const KV_RANGE: f64 = {KV_RANGE:.1f};\n"
        f"pub const STIFFNESS_RANGE: (f64, f64) = ({STIFFNESSES[0]:.1f}, {STIFFNESSES[-1]:.1f});\n"
        f"/// Lower edge, `[i_lambda][i_kv]` (0 where no gain is stable).\n"
        f"pub const LO: [[f64; N]; N] = [\n{rows(lo)}\n];\n"
        f"/// Upper edge, `[i_lambda][i_kv]` (0 where no gain is stable).\n"
        f"pub const HI: [[f64; N]; N] = [\n{rows(hi)}\n];\n"
    )


TABLE_PATH = Path(__file__).resolve().parent.parent / "src" / "certified_table.rs"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cdpr_env.certify", description=__doc__.splitlines()[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", action="store_true", help="regenerate src/certified_table.rs")
    g.add_argument("--check", action="store_true", help="recompute and compare with the shipped table")
    p.add_argument("--robot", help="a spatial robot's name or file, or a planar file beyond the "
                                   "planar core: its [certified] section")
    args = p.parse_args(argv)
    if args.robot is not None:
        try:
            return spatial_main(args)
        except (_core.CdprError, OSError) as exc:
            print(f"cdpr-certify: error: {exc}", file=sys.stderr)
            return 2
    lo, hi = compute_table()
    if args.write:
        TABLE_PATH.write_text(rust_source(lo, hi))
        print(f"wrote {TABLE_PATH}")
        return 0
    shipped_lo, shipped_hi = np.array(_core.CERTIFIED_LO), np.array(_core.CERTIFIED_HI)
    # The entries are grid multipliers lo * step^j: equal up to the last bits
    # of the power function, which differ between numpy versions.
    same = same_table(lo, shipped_lo) and same_table(hi, shipped_hi)
    print("certified table matches" if same else "certified table differs from the recomputation")
    return 0 if same else 1


def hold_radius(robot: str, m_lambda: float = 1.0, m_kv: float = 1.0, m_gain: float = 1.0,
                stiffness: float | None = None) -> float:
    """Spectral radius of the linearised 1 kHz loop holding home on a robot
    file (spatial, or planar beyond the planar core), at its law gains (the
    file's ``[gains]`` over the platform's defaults) with ``Lambda``, ``Kv``
    and the boundary-layer gain scaled by the multipliers, on the file's true
    plant (``stiffness``: every cable at that ``K``, N/m). Below 1: the hold
    is stable at these gains; the table (``--write``) checks the whole box."""
    return _core.spatial_hold_radius(robot, m_lambda, m_kv, m_gain, stiffness)


#: Grid points per action axis and stiffnesses of a spatial robot's scan.
SPATIAL_GRID_POINTS, SPATIAL_STIFFNESSES = 9, 5


def spatial_section(robot: str, grid_points: int = SPATIAL_GRID_POINTS,
                    stiffnesses: int = SPATIAL_STIFFNESSES) -> str:
    """The ``[certified]`` section of a robot file (spatial, or planar beyond
    the planar core), computed now (``--write`` uses the defaults)."""
    from cdpr_env.robot import robot_description

    box = robot_description(robot)["randomize"]
    d = _core.spatial_certify(robot, grid_points, stiffnesses)

    def rows(a):
        return "[\n" + "".join("  [" + ", ".join(repr(float(x)) for x in r) + "],\n" for r in a) + "]"

    out = ["[certified]",
           "# Generated by `python -m cdpr_env.certify --robot FILE --write`; do not edit.",
           "# Stable boundary-layer gain multipliers [lo, hi] at each grid pair",
           "# (a_Lambda, a_Kv) (rows: a_Lambda), over the box and stiffnesses below.",
           *(f"{name} = [{float(box[name][0])!r}, {float(box[name][1])!r}]"
             for name in ("stiffness", "mass", "inertia_scale", "drum_inertia", "frame_scale")),
           f"digest = \"{d['digest']}\"  # of the sections it was computed from",
           f"grid = [{', '.join(repr(float(x)) for x in d['grid'])}]",
           f"lo = {rows(d['lo'])}", f"hi = {rows(d['hi'])}"]
    return "\n".join(out) + "\n"


#: A TOML table header at the start of a line (``[name]``, ``[[name]]``);
#: the rows of a robot file's arrays start with a number, a sign or a space.
_HEADER = re.compile(r"^\[\[?\s*[A-Za-z_\"'][^\]]*\]\]?\s*(#.*)?$")


def with_section(text: str, section: str, name: str = "certified") -> str:
    """``text`` with its ``[name]`` table (header to the next table header)
    replaced by ``section``, appended at the end; every other table, before
    or after it (a ``[gains]`` section written after the table), is kept."""
    kept, inside = [], False
    for line in text.splitlines(keepends=True):
        if _HEADER.match(line.rstrip("\n")):
            inside = line.split("#")[0].strip() == f"[{name}]"
        if not inside:
            kept.append(line)
    return "".join(kept).rstrip("\n") + "\n\n" + section


def spatial_main(args) -> int:
    import tomllib

    from cdpr_env.robot import ROBOTS_DIR, SHIPPED_ROBOTS, robot_description

    if robot_description(args.robot)["planar_core"]:
        print(f"cdpr-certify: error: --robot {args.robot!r} runs on the planar core, whose table "
              "is the core's (run without --robot)", file=sys.stderr)
        return 2
    path = ROBOTS_DIR / f"{args.robot}.toml" if args.robot in SHIPPED_ROBOTS else Path(args.robot)
    text = path.read_text()
    new = with_section(text, spatial_section(args.robot))
    if args.write:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(new)
        tmp.replace(path)
        print(f"wrote the [certified] section of {path}")
        return 0
    shipped = tomllib.loads(text).get("certified")
    fresh = tomllib.loads(new)["certified"]
    same = shipped == fresh
    print("certified table matches" if same else "certified table differs from the recomputation")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
