"""The example scripts (``examples/*.py``) import as modules here: their closed forms and
set-up functions are tested without running the examples."""

import sys
from pathlib import Path

EXAMPLES = Path(__file__).parents[2] / "examples"
if str(EXAMPLES) not in sys.path:
    sys.path.insert(0, str(EXAMPLES))
