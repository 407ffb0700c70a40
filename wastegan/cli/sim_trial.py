"""``wastegan sim trial``: one perceive-plan-pick-place attempt in the Drake sorting cell."""

from __future__ import annotations
