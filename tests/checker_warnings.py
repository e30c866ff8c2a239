"""The warnings an env checker raised, less the one a machine without a display gives.

Gymnasium's ``check_env`` makes the env again in each of its declared render modes,
``"human"`` included; on a machine with no display that mode draws off-screen and
says so once per process (``rendering.NO_DISPLAY_WARNING``), so whether a checker
test sees the notice depends on which test ran first. It is a fact about the
machine, not about the env, and is left out here; every other warning counts."""

from __future__ import annotations

from bicycle_env.envs.rendering import NO_DISPLAY_WARNING


def checker_warnings(caught) -> list[str]:
    """The messages of ``caught`` (``warnings.catch_warnings(record=True)``) but the
    no-display notice."""
    return [str(w.message) for w in caught if str(w.message) != NO_DISPLAY_WARNING]
