"""Registry of trainable methods: build by name, with a helpful error for an unknown one."""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from psvdata.config import build_config
from psvnet.methods.base import Method

METHODS = {
    "psv": "psvnet.methods.psv:PSVMethod",
    "sne": "psvnet.methods.sne:SNERoadSegMethod",
    "off": "psvnet.methods.off:OFFNetMethod",
    "psvx": "psvnet.methods.psv:PSVOursMethod",
}


def method_class(name: str) -> type[Method]:
    """The Method subclass registered as ``name``."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose one of {sorted(METHODS)}")
    module, attribute = METHODS[name].split(":")
    return getattr(importlib.import_module(module), attribute)


def default_head(name: str) -> str | None:
    """The head method ``name`` predicts with when none is given (None: one head, or an unknown name)."""
    return method_class(name).default_head if name in METHODS else None


def params_base(name: str) -> str | None:
    """The method whose ``train.<base>`` and ``datasets.<d>.<base>`` sections ``name``'s own extend (None:
    its sections stand alone); "PSV-Net, ours" (``psvx``) extends ``psv``."""
    return method_class(name).params_from if name in METHODS else None


def build_method(name: str, params: dict[str, Any], input_size: tuple[int, int],
                 prior: np.ndarray | None = None) -> Method:
    """Build method ``name`` from its ``params`` (a dict validated against its ``Config``)."""
    cls = method_class(name)
    config = build_config(cls.Config, params, where=f"train.{name}")
    return cls(config, input_size, prior)
