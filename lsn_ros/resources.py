"""Locate the shipped ``models/`` folder in every install mode.

Search order:
  1. ``$LSN_ROS_MODELS`` (explicit override),
  2. the ament share directory ``share/lsn_ros/models`` (colcon build, or a wheel install,
     found through ``ament_index_python`` or ``sys.prefix``),
  3. the source tree next to this package (``pip install -e .`` installs no data_files).
"""
from __future__ import annotations

import os
from pathlib import Path
import sys

PACKAGE = 'lsn_ros'


def _share_candidates() -> list[Path]:
    out: list[Path] = []
    try:
        from ament_index_python.packages import get_package_share_directory
        out.append(Path(get_package_share_directory(PACKAGE)) / 'models')
    except Exception:  # noqa: BLE001 - no ament index, or the package is not in it
        pass
    out.append(Path(sys.prefix) / 'share' / PACKAGE / 'models')
    return out


def models_dir() -> Path:
    """Return the folder holding the shipped default checkpoints and model cards.

    Raises:
        FileNotFoundError: if no candidate exists; the message lists what was tried.
    """
    env = os.environ.get('LSN_ROS_MODELS')
    candidates = ([Path(env)] if env else []) + _share_candidates()
    candidates.append(Path(__file__).resolve().parent.parent / 'models')
    for c in candidates:
        if c.is_dir():
            return c
    tried = ', '.join(str(c) for c in candidates)
    raise FileNotFoundError(f'lsn_ros models/ folder not found; tried: {tried}. '
                            'Set LSN_ROS_MODELS to the folder holding the checkpoints.')


def default_model(name: str) -> Path:
    """Path of one shipped artifact, e.g. ``default_model('objects.pt')``."""
    path = models_dir() / name
    if not path.is_file():
        raise FileNotFoundError(f'shipped model {name!r} not found in {path.parent}; '
                                'regenerate with scripts/train_default_models.py')
    return path
