"""Suite-wide settings.

Property tests draw a fixed set of examples (``derandomize``): the suite passes or fails the same way on
every run and machine, so CI never depends on what Hypothesis happens to draw.  To look for new
counterexamples, run with ``HYPOTHESIS_PROFILE=explore`` (random draws, 10x the examples); pin what it
finds with ``@example``.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, max_examples=1000, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
