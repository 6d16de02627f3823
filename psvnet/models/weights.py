"""Local pretrained-weights files: read one, check it against a module, say clearly what is wrong.

Nothing is ever downloaded. The model-specific key layouts live with the models
(:func:`psvnet.models.sne.resnet.load_torchvision_weights`, :func:`psvnet.models.off.mit.load_mit_weights`).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from psvdata.errors import DataError

# how many offending keys an error message lists per kind
N_LISTED = 3

SAVE_HINT = ("if it is a full training checkpoint, save only its weights first: "
             "torch.save(torch.load(f, weights_only=False)['state_dict'], 'weights.pth')")


def read_state_dict(path: str | Path, what: str) -> dict[str, torch.Tensor]:
    """Read a local weights file: a plain state dict, or a checkpoint dict holding one under
    ``state_dict`` or ``model``. A DataParallel ``module.`` prefix is removed.

    Args:
        path: the ``.pth`` / ``.bin`` file (read with ``torch.load(weights_only=True)``).
        what: the kind of file expected, for the error message (e.g. "torchvision ResNet-18 weights").

    Raises:
        DataError: the file is missing, cannot be read by torch, or holds no state dict.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, f"a local file of {what}", "no such file",
                        "nothing is downloaded; point `pretrained` at a file you have, or set it to null")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for foreign or truncated files
        raise DataError(path, f"a torch state dict (.pth) of {what}", f"a file torch cannot load ({exc})",
                        SAVE_HINT) from exc
    if isinstance(obj, dict):
        for key in ("state_dict", "model"):
            if isinstance(obj.get(key), dict):
                obj = obj[key]
                break
    if not isinstance(obj, dict) or not obj or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise DataError(path, f"a state dict mapping parameter names to tensors ({what})",
                        f"a {type(obj).__name__}" + (f" with keys {', '.join(list(obj)[:N_LISTED])}"
                                                     if isinstance(obj, dict) else ""), SAVE_HINT)
    return {k.removeprefix("module."): v for k, v in obj.items()}


def listed(keys: list[str]) -> str:
    """The first :data:`N_LISTED` of ``keys``, comma-separated, with "..." when there are more."""
    return ", ".join(keys[:N_LISTED]) + (", ..." if len(keys) > N_LISTED else "")


def check_state_dict(model: nn.Module, state: dict[str, torch.Tensor], path: str | Path, expected: str,
                     found: str, hint: str = "") -> dict[str, torch.Tensor]:
    """``state`` completed for ``model.load_state_dict``, or a DataError listing what does not fit.

    BatchNorm ``num_batches_tracked`` counters are optional (files saved before PyTorch 0.4, such as
    torchvision's original ImageNet weights, lack them): absent ones are set to 0. Every other key
    of ``model`` must be present with its shape, and no other key may be present.

    Args:
        model: the module the weights are for.
        state: the file's weights under ``model``'s names.
        path: the file, for the message.
        expected: what ``model`` needs (e.g. "torchvision ResNet-18 weights").
        found: what the file holds (e.g. "ResNet-34 weights").
        hint: advice for the message.

    Raises:
        DataError: naming the file, ``expected``, ``found`` and a few missing, unexpected and
            wrong-shape keys.
    """
    own = model.state_dict()
    state = dict(state)
    for key, value in own.items():
        if key.endswith("num_batches_tracked") and key not in state:
            state[key] = torch.zeros_like(value)
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        parts = [f"{len(keys)} {kind} keys ({listed(keys)})"
                 for kind, keys in (("missing", missing), ("unexpected", unexpected)) if keys]
        if wrong:
            shapes = [f"{k} {tuple(state[k].shape)} instead of {tuple(own[k].shape)}" for k in wrong]
            parts.append(f"{len(wrong)} wrong shape keys ({listed(shapes)})")
        raise DataError(path, expected, f"{found}; " + "; ".join(parts), hint)
    return state
