"""Losses of PSV-Net: SSIM, Net-II's L2 = 0.8 (1 - SSIM) / 2 + 0.2 MSE, and Net-I's categorical-VAE loss."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def _gaussian_1d(size: int, sigma: float, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    x = torch.arange(size, dtype=dtype, device=device) - (size - 1) / 2
    g = torch.exp(-(x * x) / (2 * sigma * sigma))
    return g / g.sum()


def ssim(a: torch.Tensor, b: torch.Tensor, window: int = 11, sigma: float = 1.5, data_range: float = 1.0,
         weight: torch.Tensor | None = None) -> torch.Tensor:
    """Structural similarity per image (Wang et al. 2004: Gaussian window 11, sigma 1.5, K1 0.01, K2 0.03).

    The Gaussian filter is applied separably (1 x 11 then 11 x 1) to the five moment maps at once.

    Args:
        a, b: (B, H, W) or (B, 1, H, W) images with values in ``[0, data_range]``.
        weight: optional (B, H, W) per-pixel weights (1 valid / 0 ignored) for the mean of the SSIM map.

    Returns:
        (B,) mean SSIM (reflect padding, so the map keeps the input size).
    """
    if a.shape != b.shape:
        raise ValueError(f"ssim: shapes differ, {tuple(a.shape)} vs {tuple(b.shape)}")
    if a.ndim == 4:
        a, b = a[:, 0], b[:, 0]
    g = _gaussian_1d(window, sigma, a.dtype, a.device)
    pad = window // 2
    mode = "reflect" if min(a.shape[-2:]) > pad else "replicate"
    stack = torch.stack([a, b, a * a, b * b, a * b], 1)
    stack = F.pad(stack, (pad, pad, pad, pad), mode=mode)
    stack = F.conv2d(stack, g.view(1, 1, 1, -1).expand(5, 1, 1, window), groups=5)
    mu_a, mu_b, e_aa, e_bb, e_ab = F.conv2d(stack, g.view(1, 1, -1, 1).expand(5, 1, window, 1), groups=5).unbind(1)
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    var_a, var_b, cov = e_aa - mu_a * mu_a, e_bb - mu_b * mu_b, e_ab - mu_a * mu_b
    ssim_map = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a ** 2 + mu_b ** 2 + c1) * (var_a + var_b + c2))
    if weight is None:
        return ssim_map.flatten(1).mean(1)
    weight = weight.to(ssim_map)
    return (ssim_map * weight).flatten(1).sum(1) / weight.flatten(1).sum(1).clamp_min(1.0)


def l2_loss(target: torch.Tensor, render: torch.Tensor, lambda_ssim: float = 0.8, lambda_mse: float = 0.2,
            weight: torch.Tensor | None = None) -> torch.Tensor:
    """Net-II loss ``lambda_ssim (1 - SSIM(I_q, R2)) / 2 + lambda_mse ||I_q - R2||^2 / J`` per image.

    Args:
        target: (B, H, W) pseudo label (or GT) in {0, 1}.
        render: (B, H, W) soft rendered mask R2.
        weight: optional (B, H, W) 1 / 0 validity (ignore pixels excluded from both terms).

    Returns:
        (B,) loss per image.
    """
    target = target.to(render)
    s = ssim(target, render, weight=weight)
    err = (target - render) ** 2
    if weight is None:
        mse = err.flatten(1).mean(1)
    else:
        weight = weight.to(render)
        mse = (err * weight).flatten(1).sum(1) / weight.flatten(1).sum(1).clamp_min(1.0)
    return lambda_ssim * (1 - s) / 2 + lambda_mse * mse


def categorical_kl(q: torch.Tensor, prior: torch.Tensor) -> torch.Tensor:
    """Analytic KL(q || p) per pixel for 2-class categoricals.

    Args:
        q: (B, 2, H, W) probabilities of (not navigable, navigable).
        prior: (H, W) navigable probability pi, or (B, H, W) one per frame, strictly inside (0, 1).

    Returns:
        (B, H, W) KL in nats.
    """
    prior = prior[None] if prior.dim() == 2 else prior
    p = torch.stack([1 - prior, prior], 1).to(q)
    return (q * (torch.log(q.clamp_min(1e-12)) - torch.log(p))).sum(1)


def neti_loss(x: torch.Tensor, recons: torch.Tensor, q: torch.Tensor, prior: torch.Tensor, sigma: float,
              kl_weight: float = 1.0, observed: torch.Tensor | None = None, kl_per_pixel: bool = True
              ) -> dict[str, torch.Tensor]:
    """Net-I loss per image, normalised per pixel (the negative ELBO divided by J)::

        kl_weight * KL(q || p) / J + 1 / (2 K J sigma^2) * sum_k ( ||x - R1_k||^2 + (J / 2) log sigma^2 )

    The spec writes the reconstruction term per pixel (its 1/J); the KL, summed over the J pixels
    in the ELBO, is divided by J as well so that the two keep the ELBO's balance.

    Args:
        x: (B, 3, H, W) surface normals.
        recons: (K, B, 3, H, W) reconstructions R1 from K Monte-Carlo samples.
        q: (B, 2, H, W) encoder probabilities.
        prior: (H, W) navigable prior pi (or (B, H, W), one per frame).
        sigma: standard deviation of the Gaussian likelihood (normal units).
        kl_per_pixel: divide the KL by J (True, the ELBO's balance) or keep the spec's literal sum
            over the pixels beside the per-pixel reconstruction (False).
        observed: optional (B, 1, H, W) mask of pixels whose normal was measured; the likelihood
            covers only those (no data, no likelihood: there q is held by the KL to the prior).

    Returns:
        dict of (B,) tensors: ``loss``, ``kl`` (per pixel), ``recon`` (per pixel).
    """
    k = recons.shape[0]
    j = x.shape[-1] * x.shape[-2]
    kl = categorical_kl(q, prior).flatten(1).mean(1)
    kl_term = kl if kl_per_pixel else kl * j
    err = (recons - x[None]) ** 2
    if observed is None:
        n = torch.full((x.shape[0],), float(j), device=x.device)
    else:
        err = err * observed[None]
        n = observed.flatten(1).sum(1)
    sq = err.flatten(2).sum(2)  # (K, B)
    recon = (sq + n / 2 * math.log(sigma ** 2)).sum(0) / (2 * k * j * sigma ** 2)
    return {"loss": kl_weight * kl_term + recon, "kl": kl, "recon": recon}
