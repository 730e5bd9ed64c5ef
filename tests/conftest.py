import sys
from pathlib import Path

# make `tests.factories` importable as `factories` from any test module
sys.path.insert(0, str(Path(__file__).parent))
