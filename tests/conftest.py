import sys
from pathlib import Path

# tests/synthetic.py is a helper module of the tests, not part of the package
sys.path.insert(0, str(Path(__file__).parent))
