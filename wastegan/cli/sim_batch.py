"""``wastegan sim trials`` and ``wastegan sim tune``: batch trials with A_C/A_G/FPR and grasp tuning."""

from __future__ import annotations
