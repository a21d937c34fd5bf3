"""Where the bundled configs live."""
from __future__ import annotations

import os
from pathlib import Path


def config_dir() -> Path:
    """$FC_COMPANION_CONFIG_DIR, else configs/ beside the package (a source checkout), else
    ./configs (the Docker image's /app)."""
    env = os.environ.get("FC_COMPANION_CONFIG_DIR")
    if env:
        return Path(env)
    beside = Path(__file__).resolve().parent.parent / "configs"
    return beside if beside.is_dir() else Path.cwd() / "configs"


def bundled_config(name: str) -> Path:
    return config_dir() / name
