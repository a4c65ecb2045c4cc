"""Model registry: one builder for every model, from its name or a checkpoint's config.

Models register themselves with ``@register('name')``; the registry imports the model
modules lazily so ``build_model`` finds them all.
"""
from __future__ import annotations

import importlib
from typing import Any, Callable, TypeVar

from .base import TactileModel

_REGISTRY: dict[str, type[TactileModel]] = {}
_MODULES = ('lsn_ros.snn.lif_gnn', 'lsn_ros.snn.srm_fc', 'lsn_ros.snn.baselines',
            'lsn_ros.snn.ensemble')
M = TypeVar('M', bound=type[TactileModel])


def register(name: str) -> Callable[[M], M]:
    """Class decorator: make a :class:`TactileModel` buildable by ``name``."""
    def deco(cls: M) -> M:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f'model name {name!r} registered twice')
        cls.name = name
        _REGISTRY[name] = cls
        return cls
    return deco


def _load_all() -> None:
    for mod in _MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise


def model_names() -> list[str]:
    _load_all()
    return sorted(_REGISTRY)


def model_class(name: str) -> type[TactileModel]:
    _load_all()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f'unknown model {name!r}; known: {", ".join(sorted(_REGISTRY))}') \
            from None


def build_model(name: str, **kwargs: Any) -> TactileModel:
    """Build a model by registry name; ``kwargs`` are n_locations, n_channels, n_steps,
    n_classes and the model's hyper-parameters."""
    return model_class(name)(**kwargs)


def model_from_config(config: dict[str, Any]) -> TactileModel:
    """Rebuild a model from ``model.config`` (as stored in a checkpoint)."""
    return build_model(config['name'], **config['kwargs'])
