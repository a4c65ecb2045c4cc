"""Self-describing, atomically written model checkpoints.

One file holds everything needed to serve or continue a model (ARCHITECTURE "Checkpoint"):

=================  ==========================================================
``format_version`` integer, bumped on incompatible changes (:data:`FORMAT_VERSION`)
``model``          ``model.config``: registry name + constructor kwargs
``state_dict``     the weights
``classes``        class names, index = class id
``binning``        ``BinningConfig.to_dict()`` (bin duration, threshold, T, ...)
``layout``         ``SensorLayout.to_dict()`` (taxel coordinates, fingers)
``location_order`` the location order(s) the location neurons visit, or ``None``
``provenance``     bags + hashes, seed, versions, command, metrics, ...
``train_state``    optional: optimizer / scheduler / RNG / epoch for ``--resume``
``integrity``      sha256 over every tensor of ``state_dict`` and ``train_state``
=================  ==========================================================

Files are written to a temporary file in the destination folder, flushed, fsynced and
renamed over the destination (``os.replace``), so a reader never sees half a checkpoint
and an interrupted save leaves the previous file intact; temp files a killed save left
behind are removed by the next save of the same checkpoint. Loading uses
``torch.load(weights_only=True)``: a checkpoint holds only tensors and plain Python
values, never pickled code.

Loading refuses, with one line naming the file and the field, (a) weights whose content
hash (dtype, shape and bytes of every tensor, in a fixed order) differs from the one stored
at save time, (b) NaN/Inf weights, (c) a config block of the wrong shape (``model`` not a
mapping, ``kwargs`` null, an unknown constructor argument, ``classes`` not a list of names,
``binning``/``layout`` not a mapping, ...). Files of format 1 (no hash) still load, with
one warning line; ``lsn-ros checkpoint reseal FILE`` re-saves them with a hash.

The parts (every public name is re-exported here): :mod:`.base` (format version, errors,
:class:`Checkpoint`), :mod:`.integrity` (content hash, finite weights), :mod:`.tempfiles`
(atomic writes, stale temp files), :mod:`.config` (the config block's shape and fit),
:mod:`.storage` (save, read, load), :mod:`.sources` (bag provenance), :mod:`.command`
(``lsn-ros checkpoint``, reseal).
"""
from __future__ import annotations

import logging

import torch  # noqa: F401 - lsn_ros.checkpoint.torch, the torch the parts save with

from .base import _as_dict, _binning_from_dict, _layout_from_dict, _plain  # noqa: F401
from .base import (BagChanged, Checkpoint, CheckpointError, CheckpointMismatch,
                   FORMAT_VERSION, HASHED_SINCE, model_location_order)
from .command import add_arguments, main, reseal, run
from .config import (_CORE_KWARGS, _EDITED, _is_int, _is_real, _kind,  # noqa: F401
                     _layout_summary, _n_taxels)
from .config import check_compatible, validate_config
from .integrity import _non_finite, _walk_tensors, _WARNED_LEGACY  # noqa: F401
from .integrity import (check_finite, HASHED_PARTS, integrity_block, tensor_digest,
                        verify_integrity)
from .sources import _recorded_sources, _same_path, _short  # noqa: F401
from .sources import verify_sources
from .storage import load_checkpoint, read_raw, save_checkpoint
from .tempfiles import _process_start_time, _TEMP_CHARS  # noqa: F401
from .tempfiles import atomic_torch_save, clean_stale_temps, temp_pattern

__all__ = ['FORMAT_VERSION', 'HASHED_SINCE', 'HASHED_PARTS', 'CheckpointError', 'BagChanged',
           'CheckpointMismatch', 'Checkpoint', 'model_location_order', 'tensor_digest',
           'integrity_block', 'verify_integrity', 'check_finite', 'temp_pattern',
           'clean_stale_temps', 'atomic_torch_save', 'save_checkpoint', 'validate_config',
           'read_raw', 'check_compatible', 'load_checkpoint', 'verify_sources', 'reseal',
           'add_arguments', 'run', 'main']

log = logging.getLogger(__name__)
