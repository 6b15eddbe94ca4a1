"""Hypothesis's profiles for the suite, loaded by tests/conftest.py from HYPOTHESIS_PROFILE:

- ``ci`` (the default, and what .ci/run uses): derandomized (the same examples on every run, on
  every machine: a failure found once is found again), each property's own example budget, no
  deadline (the machine's speed is no property).
- ``dev``: random seeds and ten times the examples, for a search before a change lands
  (``HYPOTHESIS_PROFILE=dev pytest tests/test_fuzz_readers.py``). A failure it finds is kept as an
  ``@example`` of its property, so that ``ci`` checks it from then on.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", derandomize=False, deadline=None, print_blob=True)
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
if PROFILE not in ("ci", "dev"):
    raise RuntimeError(f"HYPOTHESIS_PROFILE={PROFILE!r}: the profiles are ci and dev (tests/hypothesis_profiles.py).")
settings.load_profile(PROFILE)


def Examples(n: int) -> int:
    """A property's example budget: ``n`` in ci, ten times that in dev."""
    return 10 * n if PROFILE == "dev" else n
