"""Settings shared by the reliability tests: how many generated cases each property test runs.

The default run stays quick (tens to a couple of hundred examples per property). ``FOLLOW_FUZZ_EXAMPLES=N`` runs
``N`` examples in *each* property test instead (e.g. ``FOLLOW_FUZZ_EXAMPLES=5000`` for the thorough run); add
``--hypothesis-show-statistics`` to see how many passed.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

FUZZ_EXAMPLES = int(os.environ.get("FOLLOW_FUZZ_EXAMPLES", "0") or 0)


def examples(default: int) -> int:
    """The number of examples a property test runs: ``default``, or ``$FOLLOW_FUZZ_EXAMPLES`` when set."""
    return FUZZ_EXAMPLES if FUZZ_EXAMPLES > 0 else default


def fuzz_settings(default_examples: int) -> settings:
    """Hypothesis settings for a slow-ish property: no deadline, ``examples(default_examples)`` examples."""
    return settings(max_examples=examples(default_examples), deadline=None, print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
