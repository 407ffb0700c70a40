"""Where the project's shipped assets live (``models/`` at the repository root)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
MODELS_DIR = Path(os.environ.get("WASTEGAN_MODELS", REPO_ROOT / "models"))
