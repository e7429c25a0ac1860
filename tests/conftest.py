import sys
from pathlib import Path

# The NumPy oracle lives beside the tests, not in the package.
sys.path.insert(0, str(Path(__file__).parent))


def quick_falsify(*args: str) -> str:
    """stdout of ``python -m cdpr_env.falsify --quick ARGS``, with the one
    assertion every caller needs: nothing terminated."""
    import subprocess

    out = subprocess.run([sys.executable, "-m", "cdpr_env.falsify", "--quick", *args],
                         capture_output=True, text=True, timeout=300)
    assert "total terminated: 0 " in out.stdout, out.stdout + out.stderr
    return out.stdout
