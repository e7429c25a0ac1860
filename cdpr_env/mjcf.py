"""A robot as a MuJoCo model (MJCF), from native MuJoCo parts only, so that
it can be viewed in MuJoCo's viewer and driven by one's own controllers.

    cdpr-sim export-mjcf --robot ipanema2 > ipanema2.xml
    python -m mujoco.viewer --mjcf ipanema2.xml

The model (docs/robot_files.md, "MuJoCo export"):

- the platform on a free joint (spatial robot) or on slide x, slide y and a
  hinge about z in the vertical x-y plane (planar robot), with the file's mass
  and inertia about its centre of mass;
- each drum as a slider whose coordinate ``s_i = r q_i`` is the paid-out cable
  length, of mass ``Im / r^2`` (gravity compensated: a winch on the frame),
  placed behind its anchor on the line from the home pose through the anchor;
- each cable a spatial tendon from the drum through the anchor to the
  attachment point, of length ``c + L1 - s`` (``c`` the drum's distance behind
  the anchor at ``s = 0``), with stiffness ``K`` and the dead band
  ``springlength="0 c + L0"``: the tension is ``K max(L1 - L2, 0)`` with
  ``L2 = L0 + r q``, as in the core, and a slack cable carries nothing;
- each motor a ``motor`` actuator on its drum with gear ``1 / r``: the
  control is the drum torque in N m, with the core's sign (negative torques
  reel in);
- the keyframe ``home``: at rest at the home pose, balanced with the least
  2-norm tensions of at least ``t_min`` (the core's initial state), the
  control holding it there.

Not modelled: what a robot file does not describe (the planar paper mode's
friction and disturbance settings), an axial stiffness `EA` (exported as the
constant `K = EA / L2` of the home state: MuJoCo's tendon stiffness is
constant), cable
damping only while the cable is taut (MuJoCo damps a tendon's length rate whether slack or not), and the
controllers: MuJoCo runs what you give it.
"""
from __future__ import annotations

import math
import os
from xml.sax.saxutils import quoteattr

import numpy as np

from cdpr_env import _core
from cdpr_env.robot import _spec, robot_description

#: RK4 step of the exported model (s); the cable modes of the shipped robots
#: are below 1,000 rad/s, so ``h omega`` stays under 0.1.
DEFAULT_TIMESTEP = 1e-4


def _f(x: float) -> str:
    return repr(float(x))


def _v(xs) -> str:
    return " ".join(_f(x) for x in np.ravel(xs))


def to_mjcf(robot: str | os.PathLike = "ipanema2", timestep: float = DEFAULT_TIMESTEP) -> str:
    """The MJCF text of a robot (a shipped name or a robot file): its
    simulated (``true``) plant, the one the core's runs use."""
    if isinstance(timestep, bool) or not (isinstance(timestep, (int, float)) and 1e-6 <= timestep <= 1e-2):
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'timestep': {timestep!r} (seconds, in [1e-6, 1e-2])")
    spec = _spec(robot)
    d = robot_description(spec)
    p = d["true"]
    spatial = d["kind"] == "spatial"
    m = d["cables"]
    anchors = np.asarray(p["anchors"], float)
    attach = np.asarray(p["attach"], float)
    home = np.asarray(d["home"], float)
    if not spatial:
        anchors = np.column_stack([anchors, np.zeros(m)])
        attach = np.column_stack([attach, np.zeros(m)])
        home = np.array([home[0], home[1], 0.0])
    r = float(p["drum_radius"])
    im = np.broadcast_to(np.asarray(p["drum_inertia"], float), (m,))
    k = np.broadcast_to(np.asarray(p["stiffness"], float), (m,))
    damping = np.broadcast_to(np.asarray(p["damping"], float), (m,))
    inertia = np.atleast_2d(np.asarray(p["inertia"], float))

    # The core's initial state: drum angles q0 at home, and the holding torques.
    init = _core.open_loop(spec, np.zeros((1, m)), 1e-3, 0.0)
    q0, hold = np.asarray(init["q"][0]), np.asarray(init["holding"])
    l0 = np.linalg.norm(home + attach - anchors, axis=1)   # home orientation: identity
    # A cable given by EA has K = EA / L2; MuJoCo's tendon stiffness is
    # constant, so it takes K at the home state, (EA + t) / L1 there, which
    # balances the keyframe exactly.
    axial = np.broadcast_to(np.asarray(p.get("axial_stiffness", np.zeros(m)), float), (m,))
    t0 = np.asarray(init["tension"][0], float)
    k = np.where(axial > 0, (axial + t0) / l0, k)
    lo, hi = anchors.min(axis=0), anchors.max(axis=0)
    behind = 0.5 * float(np.linalg.norm(hi - lo))          # c: drum distance behind the anchor
    g = float(d["gravity"])
    out = [f"<mujoco model={quoteattr(str(d['name']))}>",
           f"  <!-- cdpr_env export of {d['name']} (its simulated plant): {m} elastic cables on drums. -->",
           '  <compiler angle="radian" autolimits="true"/>',
           f'  <option timestep="{_f(timestep)}" integrator="RK4" '
           f'gravity="{_v([0, 0, -g] if spatial else [0, -g, 0])}"/>',
           "  <visual><global offwidth=\"1280\" offheight=\"960\"/></visual>",
           "  <default>",
           '    <geom contype="0" conaffinity="0"/>',
           '    <site size="0.03" rgba="0.2 0.2 0.2 1"/>',
           '    <tendon width="0.01" rgba="0.1 0.3 0.9 1"/>',
           "  </default>",
           "  <worldbody>",
           '    <light pos="0 0 10" dir="0 0 -1" directional="true"/>']
    for i in range(m):
        out.append(f'    <site name="anchor{i}" pos="{_v(anchors[i])}"/>')
    # The platform: a box spanning its attachment points (for viewing only).
    half = np.maximum(np.abs(attach).max(axis=0), 0.02)
    if not spatial:
        half[2] = 0.02
    # A planar platform's slide joints measure from the body's position: it
    # sits at the origin so that qpos is the pose, as a free joint's is.
    out.append(f'    <body name="platform" pos="{_v(home if spatial else np.zeros(3))}">')
    if spatial:
        out.append('      <freejoint name="platform"/>')
    else:
        out += ['      <joint name="x" type="slide" axis="1 0 0"/>',
                '      <joint name="y" type="slide" axis="0 1 0"/>',
                '      <joint name="phi" type="hinge" axis="0 0 1"/>']
    if inertia.size == 1:
        iz = float(inertia.ravel()[0])
        out.append(f'      <inertial pos="0 0 0" mass="{_f(p["mass"])}" diaginertia="{_v([iz, iz, iz])}"/>')
    else:
        full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
        out.append(f'      <inertial pos="0 0 0" mass="{_f(p["mass"])}" fullinertia="{_v(full)}"/>')
    out.append(f'      <geom type="box" size="{_v(half)}" rgba="0.8 0.5 0.2 0.6"/>')
    for i in range(m):
        out.append(f'      <site name="attach{i}" pos="{_v(attach[i])}"/>')
    out.append("    </body>")
    for i in range(m):
        out_dir = anchors[i] - home
        out_dir = out_dir / max(float(np.linalg.norm(out_dir)), 1e-12)
        pos = anchors[i] + behind * out_dir
        # gravcomp: the drums are winches on the frame, not weights on a line.
        out += [f'    <body name="drum{i}" pos="{_v(pos)}" gravcomp="1">',
                f'      <joint name="drum{i}" type="slide" axis="{_v(-out_dir)}"/>',
                f'      <inertial pos="0 0 0" mass="{_f(im[i] / r ** 2)}" diaginertia="1e-6 1e-6 1e-6"/>',
                '      <geom type="sphere" size="0.05" rgba="0.3 0.3 0.3 1"/>',
                f'      <site name="drum{i}" pos="0 0 0"/>',
                "    </body>"]
    out += ["  </worldbody>", "  <tendon>"]
    for i in range(m):
        damp = f' damping="{_f(damping[i])}"' if damping[i] > 0 else ""
        out += [f'    <spatial name="cable{i}" stiffness="{_f(k[i])}" '
                f'springlength="0 {_f(behind + l0[i])}"{damp}>',
                f'      <site site="drum{i}"/>', f'      <site site="anchor{i}"/>',
                f'      <site site="attach{i}"/>', "    </spatial>"]
    out += ["  </tendon>", "  <actuator>"]
    for i in range(m):
        out.append(f'    <motor name="drum{i}" joint="drum{i}" gear="{_f(1.0 / r)}"/>')
    out.append("  </actuator>")
    pose0 = [*home, 1.0, 0.0, 0.0, 0.0] if spatial else [home[0], home[1], 0.0]
    out += ["  <keyframe>",
            f'    <key name="home" qpos="{_v([*pose0, *(r * q0)])}" ctrl="{_v(hold)}"/>',
            "  </keyframe>", "</mujoco>"]
    if not all(math.isfinite(x) for x in (behind, *l0, *q0, *hold)):
        raise _core.SingularGeometryError(
            f"singular geometry in 'robot': {spec} gives non-finite cable lengths or home state")
    return "\n".join(out) + "\n"
