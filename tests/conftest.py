"""Settings shared by the whole test suite.

Hypothesis draws its examples from a fixed seed (``derandomize=True``): every run tries the
same examples, so a failure on one machine fails the same way on another, and
``print_blob=True`` prints the blob that replays a failing example exactly
(``@reproduce_failure``).  ``HYPOTHESIS_PROFILE=random`` draws fresh examples instead, for
a search beyond the fixed ones.
"""
from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("winchocp", derandomize=True, print_blob=True)
settings.register_profile("random", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "winchocp"))
