"""Net-I: categorical VAE over surface normals whose argmax latent is the pseudo label."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from psvnet.models.psv.unet import UNet


class NetI(nn.Module):
    """E1 (U-Net -> 2 logits per pixel), straight-through Gumbel-Softmax sampling, D1 (one convolution).

    Decision: the logits are the U-Net's output plus the prior's per-pixel log-odds (a fixed offset,
    ``log(1 - pi)`` and ``log(pi)``), so that q starts at the prior. Started from random logits the
    categorical VAE collapses to one class everywhere (the decoder never sees the second class and
    the KL to a prior below 0.5 almost everywhere favours "not navigable").

    D1 starts at zero (a random init puts its two colours far from any unit normal, and the
    reconstruction term then dominates for hundreds of steps).

    Args:
        prior: (H, W) navigable prior pi in (0, 1) at the input size.
        base, levels: U-Net width and depth.
        decoder_kernel: kernel size of the one-layer decoder D1 (2 -> 3 channels).
        prior_offset: add the prior's log-odds to the logits (False: plain U-Net logits, the paper's
            literal reading; measured in the README's departures table).
        nonnav_components: M decoder colours of the non-navigable class (1 = the paper; see
            :class:`psvnet.methods.psv.PSVConfig`); its prior ``1 - pi`` is split evenly over them.
    """

    def __init__(self, prior: torch.Tensor, base: int = 16, levels: int = 4, decoder_kernel: int = 1,
                 prior_offset: bool = True, nonnav_components: int = 1) -> None:
        super().__init__()
        m = int(nonnav_components)
        self.components = m
        self.encoder = UNet(3, m + 1, base, levels)
        self.decoder = nn.Conv2d(m + 1, 3, decoder_kernel, padding=decoder_kernel // 2)
        nn.init.zeros_(self.decoder.weight)  # R1 starts at 0, not at a random colour far from any normal
        nn.init.zeros_(self.decoder.bias)
        self.prior_offset = bool(prior_offset)
        self.register_buffer("prior_logits", self.offsets(prior))

    def offsets(self, prior: torch.Tensor) -> torch.Tensor:
        """(H, W) or (B, H, W) navigable prior -> (1 or B, M + 1, H, W) logit offsets: its log-odds split
        over the M non-navigable components, or zeros without ``prior_offset``."""
        prior = prior.float().clamp(1e-4, 1 - 1e-4)
        prior = prior[None] if prior.dim() == 2 else prior
        m = self.components
        logits = torch.stack([torch.log1p(-prior) - math.log(m)] * m + [torch.log(prior)], 1)
        return logits if self.prior_offset else torch.zeros_like(logits)

    def component_logits(self, x: torch.Tensor, prior: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 3, H, W) normals -> (B, M + 1, H, W) logits: M non-navigable components, then navigable.
        ``prior``: a per-frame (B, H, W) prior whose offsets replace the fixed prior's (None: the fixed one)."""
        if x.shape[-2:] != self.prior_logits.shape[-2:]:
            raise ValueError(f"Net-I expects inputs of size {tuple(self.prior_logits.shape[-2:])}, "
                             f"got {tuple(x.shape[-2:])}")
        return self.encoder(x) + (self.prior_logits if prior is None else self.offsets(prior))

    def aggregate(self, logits: torch.Tensor) -> torch.Tensor:
        """(B, M + 1, H, W) component logits -> (B, 2, H, W) class logits (log-sum-exp of the M
        non-navigable components; channel 1 = navigable)."""
        if self.components == 1:
            return logits
        return torch.cat([logits[:, :-1].logsumexp(1, keepdim=True), logits[:, -1:]], 1)

    def encode(self, x: torch.Tensor, prior: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 3, H, W) normals -> (B, 2, H, W) logits (channel 1 = navigable); ``prior`` as in
        :meth:`component_logits`."""
        return self.aggregate(self.component_logits(x, prior))

    def forward(self, x: torch.Tensor, temperature: float, samples: int = 1, prior: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Encode, draw ``samples`` straight-through Gumbel-Softmax samples and decode each (``prior``
        as in :meth:`component_logits`).

        Returns:
            logits (B, 2, H, W), q probabilities (B, 2, H, W), reconstructions (K, B, 3, H, W).
        """
        components = self.component_logits(x, prior)
        logits = self.aggregate(components)
        z = torch.stack([F.gumbel_softmax(components, tau=temperature, hard=True, dim=1) for _ in range(samples)])
        k, b = z.shape[:2]
        recons = self.decoder(z.flatten(0, 1)).view(k, b, 3, *x.shape[-2:])
        return logits, logits.softmax(1), recons
