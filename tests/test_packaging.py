"""The wheel, installed into a fresh venv, works away from the checkout: the
extension, the stubs, the shipped robot files, gym registration, simulate."""
from __future__ import annotations

import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_wheel_installs_into_a_fresh_venv_and_runs(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps",
                    "-q", "-w", str(wheels)], check=True, capture_output=True, timeout=900)
    (wheel,) = wheels.glob("cdpr_env-*.whl")
    assert "abi3" in wheel.name
    env = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env)
    py = env / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
                   check=True, capture_output=True, timeout=300)
    # The dependencies come from this environment (listed, so nothing is
    # fetched); the venv's own site-packages, with the wheel, comes first.
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    script = (
        "import gymnasium as gym, cdpr_env, pathlib\n"
        "assert 'site-packages' in cdpr_env.__file__, cdpr_env.__file__\n"
        "assert (cdpr_env.ROBOTS_DIR / 'ipanema2.toml').exists()\n"
        "assert pathlib.Path(cdpr_env.__file__).with_name('_core.pyi').exists()\n"
        "env = gym.make('cdpr_env/CableRobot-v1'); env.reset(seed=0); env.step(env.action_space.sample())\n"
        "assert not cdpr_env.simulate('B', duration=2.0).diverged\n"
        "assert cdpr_env.simulate('S', robot='ipanema2', duration=2.0).diverged is None\n"
        "print('ok', cdpr_env.__version__)\n"
    )
    out = subprocess.run([str(py), "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.startswith("ok"), out.stderr
