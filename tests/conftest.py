import sys
from pathlib import Path

# The NumPy oracle lives beside the tests, not in the package.
sys.path.insert(0, str(Path(__file__).parent))
