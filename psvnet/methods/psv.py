"""PSV-Net (Chen et al., RA-L 2023) behind the :class:`~psvnet.methods.base.Method` interface (``psv``).

Net-I (categorical VAE over surface normals) produces a pseudo label; Net-II (IFE + GCN, decoder =
the differentiable renderer of :mod:`psvnet.render`) fits a polyline to it. Both train jointly, each
with its own Adam optimiser; Net-I is frozen once the share ``freeze_net1_at`` of the run's epochs is done
(paper: after epoch 3 of 15, 0.2), so the same setting holds for any training budget.

Two rows wherever PSV-Net is reported: ``psv`` (the paper's method, with the implementation decisions below)
and "PSV-Net, ours" ``psvx`` (:class:`PSVOursMethod`: the same plus three departures, Net-I's per-frame
barrier prior, ``prior_mode: barrier``, the same barrier region as a fourth input channel of E2,
``net2_barrier``, and the region bounded by a change of colour from the ground in front of the vehicle instead
of the prior's floor, ``barrier_colour: 0.03`` with ``barrier_floor: 0``). The barrier prior is what makes the
masks follow the scene: with one fixed prior and normals that show only "flat or not", Net-I can only carve
obstacles out of the prior's outline, so its pseudo label (and Net-II's masks) stay nearly the same for every
frame; the flat ground reachable from the bottom border without crossing a kerb, verge or wall
(:func:`barrier_region`) is a per-frame cue of where the road ends. E2 then has to find that edge again from
the normals of a few dozen training frames; given the region itself as an input it fits its pseudo labels on
new frames. Measured on the validation frames (0 %, seeds 0-2, ``evals/departures/``: 12 KITTI / 10 Cityscapes
frames): Net-II 0.657 (paper) -> 0.730 (barrier prior) -> 0.761 (+ E2 sees the region) on KITTI, 0.735 ->
0.809 -> 0.834 on Cityscapes; pairwise IoU 0.990 -> 0.721 -> 0.660 / 0.893 -> 0.686 -> 0.647 (GT 0.558 /
0.591). The other Net-II departures tried beside it (a per-frame barrier start, a learned column start, a
linear rate decay, column gaps bridged, two combinations) are in the same tables. The colour barrier closes
the flush edges the normals cannot see (a dirt trail in grass, a road beside a flat verge): with it and no
floor, validation Net-II 0.766 (KITTI), 0.869 (Cityscapes) and 0.703 on ORFD's labelled train + val frames for
the KITTI-trained run (0.761 / 0.834 / 0.453 without it); chromaticity 0.02 / 0.05 and 0.03 with the 0.2 floor
were measured beside it. The barrier's floor 0.2 and dilation 1 were chosen without training from 8 tried
settings (floor 0.05 / 0.2 / 0.3 / 0.5 x dilation 0 / 1) on the validation frames of an earlier, smaller data
revision (``evals/departures/data_r1/``).

Decisions (model-spec [decide] items; the numbers were chosen on the synthetic scenes):

* Gumbel-Softmax temperature: straight-through hard samples, annealed geometrically from
  ``gumbel_start`` (1.0) to ``gumbel_end`` (0.5) over the epochs Net-I trains.
* Likelihood: sigma = 0.3 (normal units). Why it matters, measured: D1 maps each class to one
  colour, and the non-navigable colour it learns is the mean normal of the non-navigable pixels, most
  of which are flat (sidewalks, terrain) or cancel out (walls facing left and right): at the end of
  training it lies within ~0.15 of the navigable one (KITTI (0.02, -0.78, 0.04) vs (-0.03, -0.95,
  0.03)). The likelihood gap between the classes is then ~0.4 / (2 sigma^2) nats for a wall pixel,
  against the prior's log-odds of up to +-2.4: with sigma 0.5 (0.8 nats) Net-I keeps 94 % of the
  obstacle pixels inside the prior's region navigable on synthetic KITTI, with 0.3 (2.2 nats) 74 %.
  Demo, 0 % labels, seeds 0-2, the validation frames (`psvnet departures`, ``evals/departures/data_r1/``): KITTI
  Net-I 0.775 vs 0.770 and Net-II 0.768 vs 0.762 at sigma 0.5; Cityscapes Net-I 0.710 vs 0.704, Net-II
  0.746 vs 0.737. (0.25 carved more but let flat sidewalks in, 0.2 fell below the prior: measured on
  the test split by an earlier revision, before choices moved to validation; not re-measured.)
* K = 2 Monte-Carlo samples, KL weight 1 without warm-up (the prior is what makes channel 1 mean
  "navigable"; a warm-up would let the label flip; a linear warm-up over half of Net-I's steps
  measured no different on KITTI).
* Labelled frames: the GT replaces the pseudo label as Net-II's target wherever the GT is not
  ignore, and Net-I gets an extra cross-entropy term (weight ``ce_weight``) on those pixels.
* Net-II input: the surface normals (``net2_input``), as Net-I sees them. The paper's E2 takes "the
  image"; normals carry the geometry the pseudo labels come from and transfer across domains
  (KITTI -> ORFD) far better than RGB appearance. ``rgb`` and ``both`` (6 channels) are options.
* Net-I's logits start at the prior (its log-odds are a fixed offset of E1's output), which
  avoids the collapse of the categorical VAE to one class (see :class:`psvnet.models.psv.neti.NetI`).
* Initial polyline: the 0.5 level line of the prior (see :func:`psvnet.models.psv.netii.initial_polyline`).
* Renderer: polygon mode (measured faster than the triangle route, no seams; see
  :mod:`psvnet.render`), tau = 1 px at the network input size, 3 auxiliary bottom points placed
  ``render_margin`` px outside the image (the end vertices slide on vertical lines as far outside).
* Net-II's loss is applied to the polyline after the second move, plus a small edge-length term.
* Net-II's target at 0 % labels: the pseudo label's :func:`column_runs` (per column, the run of
  navigable pixels met first from the bottom border up), not I_q itself (the paper). A polyline region
  holds exactly one such run per column, so the holes Net-I cuts for obstacles and the islands behind
  them are targets it cannot fit, and the L2 pulls the boundary to a compromise. Measured (demo, 0 %,
  seeds 0-2, the validation frames, ``evals/departures/data_r1/``): KITTI Net-II 0.768 vs 0.755, Cityscapes
  0.746 vs 0.738; the outdoor route world's E2 mask IoU 0.714-0.728 vs 0.587-0.596 (chosen on its test
  routes by an earlier revision, `reports/planner_route`).
  GT labels, where a frame has them, stay Net-II's target as they are.
* Net-II's vertices keep their x within +-0.45 of the initial spacing and y is hard-clamped to the
  image (see :class:`psvnet.models.psv.netii.NetII`); each IFE level's samples pass a LayerNorm.

Demo profile (``params.yaml``): the common budget of 200 optimiser steps at batch 2 and 64x208 inputs
(9 epochs of the 48 KITTI training frames), Net-I trained for the first 60 % (about 120 steps: with
fewer than ``MIN_NET1_STEPS`` q stays at the prior). On synthetic KITTI at 0% labels the result is
bounded by what normals can tell apart: paved sidewalks are as flat as the road, so Net-I's pseudo label
is the prior minus the non-flat pixels (README, "Results on the synthetic demo").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from psvdata.errors import ConfigError
from psvdata.labels import IGNORE
from psvnet.losses import l2_loss, neti_loss
from psvnet.methods.base import Method
from psvnet.metrics import navigable
from psvnet.models.psv.neti import NetI
from psvnet.models.psv.netii import NetII, initial_polyline
from psvnet.normal_cues import non_flat, observed_normals
from psvnet.render import render_region

Net2Input = Literal["normals", "rgb", "both"]
MIN_NET1_STEPS = 100  # optimiser steps Net-I needs before it freezes (measured on the synthetic demo)


@dataclass(frozen=True)
class PSVConfig:
    """PSV-Net hyper-parameters (``train.psv`` in ``params.yaml``); defaults are the demo profile.

    Paper profile: ``vertices`` 30 (KITTI) / 50 (Cityscapes), ``net1_base`` 16, ``net2_base`` 16,
    ``gcn_hidden`` 192, ``gcn_blocks`` 6, ``lr1`` 1e-3, ``lr2`` 1e-4, ``freeze_net1_at`` 0.2 (after
    epoch 3 of 15), ``decoder_lr`` None, ``lambda_ssim`` 0.8, ``lambda_mse`` 0.2.

    Attributes:
        vertices: polyline vertices T.
        n_aux: fixed auxiliary points on the bottom border (>= 2).
        net1_base, net1_levels: Net-I U-Net width and depth; decoder_kernel: D1's kernel size.
        net2_base: IFE width (16 = Pixel2Mesh); gcn_hidden, gcn_blocks: GCN width and residual blocks.
        net2_input: E2 input ``normals``, ``rgb`` or ``both``.
        lr1, lr2: Adam learning rates of Net-I and Net-II (demo: the paper's 1e-3 / 1e-4 x 1/3, chosen on KITTI's
            validation frames by ``psvnet tune``, :mod:`psvnet.tune`).
        decoder_lr: Adam learning rate of D1 (None = ``lr1``); D1 has 9 weights and must learn two
            colours quickly in the short demo schedule: 10 x ``lr1``.
        edge_weight: weight of the edge-length regulariser of the polyline (Pixel2Mesh's edge loss:
            mean squared edge length over that of the evenly spaced initial polyline), which keeps
            the vertices spread along the boundary (moving them along it does not change L2).
        freeze_net1_at: share of the run's epochs after which Net-I is frozen: it trains the first
            ``max(1, round(freeze_net1_at * epochs))`` epochs (paper 3 of 15 = 0.2).
        gumbel_start, gumbel_end: Gumbel-Softmax temperature schedule.
        sigma, mc_samples, kl_weight: Net-I likelihood std, Monte-Carlo samples K, KL weight.
        ce_weight: weight of Net-I's cross-entropy on labelled pixels.
        lambda_ssim, lambda_mse: weights of Net-II's loss.
        render_mode, render_tau, render_band, render_margin: renderer settings (pixels).
        prior_offset, kl_per_pixel, masked_likelihood: our departures from the paper's literal Net-I
            (the prior's log-odds added to the logits, the KL divided by J like the reconstruction,
            the likelihood over measured normals only); False restores the literal form, for the
            measurement of each departure (README, "Departures").
        net2_target: Net-II's target where a frame has no label: ``columns`` (the pseudo label's
            :func:`column_runs`, what a polyline region can hold) or ``pseudo`` (I_q itself, the paper).
        nonnav_components: M colours of D1 for the non-navigable class (1 = the paper: one per class). With
            M > 1, E1 outputs M + 1 logits whose M non-navigable ones are summed (log-sum-exp) into the
            class, the KL and the pseudo label use the two classes, and D1 decodes the (M + 1)-way sample:
            the non-navigable class becomes a mixture (flat sidewalks + walls), measured and not adopted
            (README, "Departures": fewer obstacles called navigable, no mIoU gain).
        prior_mode: Net-I's prior: ``fixed`` (the paper: the same 10-label average for every frame) or
            ``barrier`` (ours, "PSV-Net, ours"): per frame, ``(1 - barrier_weight) * prior + barrier_weight *
            B`` with B the :func:`barrier_region` of the frame's normals (the flat region connected to the
            bottom border and bounded by non-flat barriers, kept where the prior is >= ``barrier_floor``;
            barriers dilated ``barrier_dilate`` px so a kerb's one-pixel gaps hold). The fixed prior stays
            a weak term; the frame's geometry moves the boundary to its kerbs and verges.
        prior_temperature: the fixed prior's log-odds divided by this (1 = the paper; > 1 flattens it so
            the normals can move the boundary).
        net2_init: Net-II's start: ``prior`` (the paper: the prior's 0.5 level line, the same polyline for
            every frame) or ``barrier`` (the top of the frame's :func:`barrier_region` at each vertex's x;
            the GCN refines a frame-dependent outline instead of having to find the kerb from a fixed line;
            no ONNX export, the labelling runs outside the graph) or ``columns`` (learned: a soft-argmax over the
            rows of each vertex's column of a boundary score map that E2 computes from its own input and IFE
            levels, :class:`psvnet.models.psv.netii.ColumnStart`; exports to ONNX, no labelling outside E2).
        target_gap: Net-II's target bridges vertical gaps of at most this many rows between navigable
            pixels of a column (:func:`bridge_gaps`) before its :func:`column_runs` (0 = none, the paper): a
            stereo-noise speckle or lane mark inside the road otherwise ends the column's run early.
        net2_schedule: Net-II's learning rate over the run: ``constant`` (the paper: Adam at ``lr2``) or
            ``linear`` (decayed per epoch from ``lr2`` to ``lr2 / epochs`` in the last epoch): with batches of two
            frames E2's training IoU swings by +-0.1 between monitored epochs up to the end of a constant-rate
            run, and its last weights are what PSV-Net keeps.
        net2_barrier: E2 also sees the frame's :func:`barrier_region` (its :func:`column_runs`, 0 / 1) as one more
            input channel: the per-frame cue Net-I's barrier prior reads, which E2 otherwise has to infer from the
            normals of a few dozen training frames (no ONNX export: the labelling runs outside the graph).
        barrier_colour: > 0: the :func:`barrier_region` is also bounded by a change of colour, the
            :func:`colour_barrier` of the frame's RGB at this chromaticity distance (0 = normals only, the
            barrier of the normals' geometry); Net-I's prior and E2's channel then read the RGB too.
    """

    vertices: int = 30
    n_aux: int = 3
    net1_base: int = 8
    net1_levels: int = 3
    decoder_kernel: int = 1
    net2_base: int = 8
    gcn_hidden: int = 64
    gcn_blocks: int = 2
    net2_input: Net2Input = "normals"
    lr1: float = 3.333e-4
    decoder_lr: float | None = 3.333e-3
    lr2: float = 3.333e-5
    edge_weight: float = 0.02
    freeze_net1_at: float = 0.6
    gumbel_start: float = 1.0
    gumbel_end: float = 0.5
    sigma: float = 0.3
    mc_samples: int = 2
    kl_weight: float = 1.0
    ce_weight: float = 1.0
    lambda_ssim: float = 0.8
    lambda_mse: float = 0.2
    render_mode: Literal["polygon", "triangles"] = "polygon"
    render_tau: float = 1.0
    render_band: float = 8.0
    render_margin: float = 3.0
    prior_offset: bool = True
    kl_per_pixel: bool = True
    masked_likelihood: bool = True
    nonnav_components: int = 1
    net2_target: Literal["pseudo", "columns"] = "columns"
    prior_mode: Literal["fixed", "barrier"] = "fixed"
    barrier_weight: float = 0.8
    barrier_floor: float = 0.2
    barrier_dilate: int = 1
    prior_temperature: float = 1.0
    net2_init: Literal["prior", "barrier", "columns"] = "prior"
    target_gap: int = 0
    net2_schedule: Literal["constant", "linear"] = "constant"
    net2_barrier: bool = False
    barrier_colour: float = 0.0


def column_runs(mask: torch.Tensor) -> torch.Tensor:
    """(B, H, W) bool -> the part a polyline region can hold: per column, the first run of ``True``
    pixels met from the bottom border up (rows below it skipped, everything above its end dropped)."""
    up = mask.flip(1)
    started = up.int().cummax(1).values.bool()
    ended = (started & ~up).int().cummax(1).values.bool()
    return (up & ~ended).flip(1)


def bridge_gaps(mask: torch.Tensor, rows: int) -> torch.Tensor:
    """(B, H, W) bool with every vertical run of ``False`` of at most ``rows`` pixels that has ``True`` both
    above and below it in its column set to ``True`` (a one-dimensional closing per column)."""
    if rows <= 0:
        return mask
    h = mask.shape[1]
    index = torch.arange(h, device=mask.device).view(1, h, 1).expand_as(mask)
    above = torch.where(mask, index, torch.full_like(index, -1)).cummax(1).values
    below = torch.where(mask, index, torch.full_like(index, h)).flip(1).cummin(1).values.flip(1)
    return mask | ((above >= 0) & (below < h) & (below - above - 1 <= rows))


def column_tops(region: torch.Tensor, xs: torch.Tensor) -> torch.Tensor:
    """(B, H, W) bool region whose columns are runs from the bottom (:func:`column_runs`) -> (B, T, 2) vertices:
    x = ``xs`` (T,), y = the top edge of the region in the column nearest x (the bottom border where the column
    is empty), the rule of :func:`psvnet.models.psv.netii.initial_polyline` applied to one frame."""
    h, w = region.shape[1:]
    cols = region[:, :, xs.round().clamp(0, w - 1).long()]
    first = torch.where(cols.any(1), cols.float().argmax(1), torch.full_like(cols[:, 0], h, dtype=torch.float32))
    return torch.stack([xs.expand_as(first), first - 0.5], -1)


def seed_zone(prior: np.ndarray, seed_rows: float = 0.1) -> np.ndarray:
    """(H, W) bool: where the region of :func:`barrier_region` starts, the bottom ``seed_rows`` share of the
    rows inside the (H, W) prior's 0.5 region (the ground the vehicle stands on)."""
    rows = max(1, int(round(seed_rows * prior.shape[0])))
    zone = np.zeros(prior.shape, bool)
    zone[-rows:] = prior[-rows:] >= 0.5
    return zone


def colour_barrier(rgb: torch.Tensor, zone: np.ndarray, threshold: float) -> np.ndarray:
    """(B, H, W) bool: pixels whose chromaticity differs from the ground the vehicle stands on.

    Chromaticity (r, g) = (R, G) / (R + G + B) ignores brightness, so a shadow on the road is no edge; the
    reference is the median chromaticity of the frame's ``zone`` (:func:`seed_zone`), and a pixel farther
    than ``threshold`` from it (Euclidean, chromaticity units) is a barrier. Isolated pixels are dropped (an
    opening with the 3x3 cross, the image's border counted as barrier so the edge rows and columns keep
    theirs). The appearance model of self-supervised road detection (the image patch in front of the vehicle
    defines what road looks like, Dahlkamp et al., RSS 2006), reduced to one colour: it closes the flush
    edges the normals cannot see (a dirt trail in grass, a road beside a verge).

    Args:
        rgb: (B, 3, H, W) colour in [0, 1]; zone: (H, W) bool; threshold: > 0.
    """
    from scipy import ndimage

    x = rgb.detach().cpu().numpy().astype(np.float64)
    chroma = x[:, :2] / (x.sum(1, keepdims=True) + 1e-3)  # (B, 2, H, W)
    cross = ndimage.generate_binary_structure(2, 1)
    out = np.zeros((x.shape[0], *x.shape[2:]), bool)
    for i in range(x.shape[0]):
        reference = np.median(chroma[i][:, zone], axis=1)
        far = np.linalg.norm(chroma[i] - reference[:, None, None], axis=0) > threshold
        out[i] = ndimage.binary_dilation(ndimage.binary_erosion(far, cross, border_value=1), cross)
    return out


def barrier_region(normals: torch.Tensor, prior: torch.Tensor, floor: float = 0.2, dilate: int = 1,
                   seed_rows: float = 0.1, rgb: torch.Tensor | None = None, colour: float = 0.0) -> torch.Tensor:
    """(B, H, W) bool: the flat ground reachable from the bottom of the image without crossing a barrier.

    Barriers are the :func:`non_flat` pixels (kerb faces, verges, walls, cars), dilated ``dilate`` times
    (3x3 cross) so a kerb seen in every other row still closes. Passable pixels are measured, not a
    barrier, and where the prior is >= ``floor`` (the prior as a weak term: where a flush edge leaves no
    barrier, the region stops at the prior's faint outline instead of running over the whole plain).
    The region is the union of the 4-connected passable components that touch the bottom ``seed_rows``
    share of the rows inside the prior's 0.5 region (:func:`seed_zone`), with its enclosed holes filled (an
    isolated noisy normal inside the road is no obstacle). With ``colour`` > 0 the :func:`colour_barrier` of
    ``rgb`` at that threshold is a barrier too.

    Args:
        normals: (B, 3, H, W) unit normals; prior: (H, W) navigable prior at the same size;
        rgb: (B, 3, H, W) colour in [0, 1], needed when ``colour`` > 0.
    """
    from scipy import ndimage

    barrier = non_flat(normals).cpu().numpy()
    measured = observed_normals(normals)[:, 0].bool().cpu().numpy()
    pi = prior.detach().cpu().numpy()
    zone = seed_zone(pi, seed_rows)
    if colour > 0 and rgb is None:
        raise ValueError("barrier_region: colour > 0 needs the frames' rgb")
    coloured = colour_barrier(rgb, zone, colour) if colour > 0 else np.zeros(barrier.shape, bool)
    cross = ndimage.generate_binary_structure(2, 1)
    out = np.zeros(barrier.shape, bool)
    for i in range(barrier.shape[0]):
        wall = ndimage.binary_dilation(barrier[i], cross, iterations=dilate) if dilate > 0 else barrier[i]
        labels, _ = ndimage.label(measured[i] & ~(wall | coloured[i]) & (pi >= floor), cross)
        seeds = np.unique(labels[zone & (labels > 0)])
        if seeds.size:
            out[i] = ndimage.binary_fill_holes(np.isin(labels, seeds))
    return torch.from_numpy(out).to(normals.device)


class PSVMethod(Method):
    """PSV-Net: Net-I pseudo labels + Net-II polyline fitted through the differentiable renderer.

    Args:
        config: :class:`PSVConfig`.
        input_size: (H, W) network input.
        prior: (H, W) float32 navigable prior at ``input_size`` (required: Net-I's KL target).
    """

    name = "psv"
    Config = PSVConfig
    heads = ("net2", "net1", "prior", "init", "geometric", "barrier")
    default_head = "net2"
    renders_polyline = True

    def __init__(self, config: PSVConfig, input_size: tuple[int, int], prior: np.ndarray | None = None) -> None:
        super().__init__(config, input_size, prior)
        if prior is None:
            raise ConfigError("psv: PSV-Net needs the Net-I prior (--prior PATH, the .npy of `psvdata prior`)")
        prior = np.asarray(prior, dtype=np.float32)
        if prior.shape != self.input_size:
            raise ConfigError(f"psv: prior of shape {prior.shape} does not match the input size {self.input_size}")
        if not 0.0 < config.freeze_net1_at <= 1.0:
            raise ConfigError(f"psv: freeze_net1_at is a share of the run's epochs in (0, 1], "
                              f"got {config.freeze_net1_at}")
        if config.nonnav_components < 1:
            raise ConfigError(f"psv: nonnav_components must be >= 1, got {config.nonnav_components}")
        if config.vertices < 2 or config.n_aux < 2:
            raise ConfigError(f"psv: need vertices >= 2 and n_aux >= 2, got {config.vertices}, {config.n_aux}")
        if config.prior_temperature <= 0:
            raise ConfigError(f"psv: prior_temperature must be > 0, got {config.prior_temperature}")
        c = config
        if not (0.0 <= c.barrier_weight < 1.0 and 0.0 <= c.barrier_floor <= 1.0 and c.barrier_dilate >= 0
                and c.barrier_colour >= 0):
            raise ConfigError("psv: need 0 <= barrier_weight < 1, 0 <= barrier_floor <= 1, barrier_dilate >= 0 and "
                              f"barrier_colour >= 0, got {c.barrier_weight}, {c.barrier_floor}, {c.barrier_dilate}, "
                              f"{c.barrier_colour}")
        if c.target_gap < 0:
            raise ConfigError(f"psv: target_gap is a number of rows >= 0, got {c.target_gap}")
        table = torch.from_numpy(prior.copy())
        if config.prior_temperature != 1.0:
            table = torch.sigmoid(torch.logit(table.clamp(1e-4, 1 - 1e-4)) / config.prior_temperature)
        self.register_buffer("prior", table)
        self.net1 = NetI(self.prior, config.net1_base, config.net1_levels, config.decoder_kernel,
                         config.prior_offset, config.nonnav_components)
        channels = (6 if config.net2_input == "both" else 3) + int(config.net2_barrier)
        init = initial_polyline(config.vertices, self.input_size, prior, config.render_margin)  # 0.5 line: T-free
        self.net2 = NetII(channels, self.input_size, init, config.net2_base, config.gcn_hidden, config.gcn_blocks,
                          config.render_margin, column_start=config.net2_init == "columns")
        self.gumbel_temperature = config.gumbel_start

    @property
    def net1_frozen(self) -> bool:
        """True once Net-I's parameters no longer train."""
        return not next(self.net1.parameters()).requires_grad

    def required_inputs(self, head: str | None = None) -> tuple[str, ...]:
        """Batch keys :meth:`predict` reads for ``head`` (image folders must provide them)."""
        c = self.config
        if head in ("prior", "init", "geometric") or (head == "net1" and c.prior_mode == "fixed"):
            return ("normals",)
        needs = {"normals"}
        if head not in ("net1", "barrier"):
            needs = set({"normals": ("normals",), "rgb": ("rgb",), "both": ("rgb", "normals")}[c.net2_input])
            needs |= {"normals"} if self.net2_reads_barrier else set()
        if c.barrier_colour > 0 and (head in ("net1", "barrier") or self.net2_reads_barrier):
            needs.add("rgb")
        return tuple(k for k in ("rgb", "normals") if k in needs)

    def net2_image(self, batch: dict[str, torch.Tensor], region: torch.Tensor | None = None) -> torch.Tensor:
        """E2's input for a batch: normals, RGB or both (B, 3 or 6, H, W), with ``net2_barrier`` one more channel,
        the :func:`column_runs` of the frame's barrier ``region`` (computed from the normals when None)."""
        mode = self.config.net2_input
        if mode == "normals":
            image = batch["normals"].float()
        elif mode == "rgb":
            image = batch["rgb"].float()
        else:
            image = torch.cat([batch["rgb"].float(), batch["normals"].float()], 1)
        if not self.config.net2_barrier:
            return image
        if region is None:
            region = self.barrier(batch)
        return torch.cat([image, column_runs(region)[:, None].to(image.dtype)], 1)

    def render(self, polyline: torch.Tensor, hard: bool = False, size: tuple[int, int] | None = None) -> torch.Tensor:
        """Render (B, T, 2) polylines (pixels of ``size``, default the input size) -> (B, H, W)."""
        c = self.config
        size = self.input_size if size is None else size
        scale = size[0] / self.input_size[0]
        return render_region(polyline, size, mode=c.render_mode, tau=c.render_tau, band=c.render_band,
                             n_aux=c.n_aux, margin=c.render_margin * scale, hard=hard)

    @property
    def net2_reads_barrier(self) -> bool:
        """True when E2 reads the frame's :func:`barrier_region` (its start or an input channel): a labelling
        outside E2's graph."""
        return self.config.net2_init == "barrier" or self.config.net2_barrier

    @property
    def reads_barrier(self) -> bool:
        """True when Net-I's prior or Net-II reads the frame's :func:`barrier_region`."""
        return self.config.prior_mode == "barrier" or self.net2_reads_barrier

    def frame_region(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The (B, H, W) bool :func:`barrier_region` of a batch's frames (normals, and RGB with ``barrier_colour``)."""
        c = self.config
        rgb = batch["rgb"].float() if c.barrier_colour > 0 else None
        return barrier_region(batch["normals"].float(), self.prior, c.barrier_floor, c.barrier_dilate, rgb=rgb,
                              colour=c.barrier_colour)

    def barrier(self, batch: dict[str, torch.Tensor]) -> torch.Tensor | None:
        """The frames' :meth:`frame_region` when :attr:`reads_barrier`, else None."""
        return self.frame_region(batch) if self.reads_barrier else None

    def frame_prior(self, region: torch.Tensor | None) -> torch.Tensor | None:
        """Net-I's per-frame (B, H, W) prior under ``prior_mode: barrier`` from the frame's :meth:`barrier`
        region; None for the fixed prior."""
        c = self.config
        if c.prior_mode == "fixed":
            return None
        return ((1 - c.barrier_weight) * self.prior + c.barrier_weight * region.float()).clamp(1e-3, 1 - 1e-3)

    def polyline_region(self, mask: torch.Tensor) -> torch.Tensor:
        """(B, H, W) bool -> what Net-II is fitted to: gaps of up to ``target_gap`` rows bridged per column,
        then (``net2_target: columns``) the :func:`column_runs`."""
        mask = bridge_gaps(mask, self.config.target_gap)
        return column_runs(mask) if self.config.net2_target == "columns" else mask

    def start_vertices(self, region: torch.Tensor | None) -> torch.Tensor | None:
        """Net-II's (B, T, 2) per-frame start under ``net2_init: barrier`` (the top of the frame's barrier
        region, through :meth:`polyline_region`, at each vertex's x); None = the fixed initial polyline."""
        if self.config.net2_init != "barrier":  # prior: the fixed line; columns: E2's own learned start
            return None
        return column_tops(column_runs(self.polyline_region(region)), self.net2.init[:, 0])

    def polylines(self, batch: dict[str, torch.Tensor], region: torch.Tensor | None = None) -> torch.Tensor:
        """E2's final (B, T, 2) polylines of a batch (``region``: its :meth:`barrier`, computed when None)."""
        if region is None and self.net2_reads_barrier:
            region = self.barrier(batch)
        return self.net2(self.net2_image(batch, region), self.start_vertices(region))[-1]

    def pseudo_label(self, normals: torch.Tensor, region: torch.Tensor | None) -> torch.Tensor:
        """(B, H, W) long: Net-I's pseudo label I_q = argmax q (no noise); ``region``: the :meth:`barrier`."""
        return self.net1.encode(normals, self.frame_prior(region)).argmax(1)

    def stage_masks(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """(B, H, W) bool masks of every stage from the input to Net-II's output (:mod:`psvnet.diagnose`):
        ``prior`` (fixed 0.5 region), ``geometric``, ``barrier`` (training-free cues of the normals),
        ``frame_prior`` (Net-I's prior of the frame, 0.5 region), ``net1`` (pseudo label), ``net2_target``
        (what Net-II is fitted to at 0 % labels), ``net2`` (E2's rendered output)."""
        x = batch["normals"].float()
        prior = navigable(self.prior)[None].expand(x.shape[0], -1, -1)
        region = self.frame_region(batch)
        used = region if self.reads_barrier else None
        frame_prior = self.frame_prior(used)
        pseudo = self.pseudo_label(x, used).bool()
        return {"prior": prior, "geometric": prior & ~non_flat(x), "barrier": column_runs(region),
                "frame_prior": prior if frame_prior is None else frame_prior > 0.5,
                "net1": pseudo, "net2_target": self.polyline_region(pseudo),
                "net2": self.render(self.polylines(batch, used), hard=True) > 0.5}

    def net1_epochs(self, epochs: int) -> int:
        """Epochs Net-I trains in a run of ``epochs`` (``freeze_net1_at`` of them, at least 1)."""
        return max(1, min(epochs, round(self.config.freeze_net1_at * epochs)))

    def schedule_warnings(self, epochs: int, steps_per_epoch: int) -> list[str]:
        """A warning when Net-I trains fewer than ``MIN_NET1_STEPS`` optimiser steps (q then stays at
        the prior: measured on the synthetic demo, README "Results")."""
        steps = self.net1_epochs(epochs) * steps_per_epoch
        if steps >= MIN_NET1_STEPS:
            return []
        return [f"psv: Net-I trains only {steps} optimiser steps ({self.net1_epochs(epochs)} epochs x "
                f"{steps_per_epoch}) before it freezes, fewer than the {MIN_NET1_STEPS} it needs to leave "
                "the prior; raise the budget (train.common.steps) or train.psv.freeze_net1_at"]

    def on_epoch_start(self, epoch: int, epochs: int) -> None:
        """Freeze Net-I once its :meth:`net1_epochs` are done; set the Gumbel temperature of the epoch."""
        c = self.config
        trained = self.net1_epochs(epochs)
        frozen = epoch >= trained
        for p in self.net1.parameters():
            p.requires_grad_(not frozen)
        span = max(1, trained - 1)
        t = min(1.0, epoch / span)
        self.gumbel_temperature = float(c.gumbel_start * (c.gumbel_end / c.gumbel_start) ** t)

    def forward(self, batch: dict[str, torch.Tensor], epoch: int) -> dict[str, torch.Tensor]:
        """Losses: ``net1`` (Net-I's, 0 once frozen), ``net2`` (L2 of the final polyline + edge term), ``loss``."""
        c = self.config
        x = batch["normals"].float()
        label = batch["label"].long()
        label = torch.where(batch["has_label"].view(-1, 1, 1).bool(), label, torch.full_like(label, IGNORE))
        valid = label != IGNORE
        out: dict[str, torch.Tensor] = {}
        region = self.barrier(batch)
        if self.net1_frozen:
            with torch.no_grad():
                pseudo = self.pseudo_label(x, region)
            loss1 = x.new_zeros(())
        else:
            frame_prior = self.frame_prior(region)
            logits, q, recons = self.net1(x, self.gumbel_temperature, c.mc_samples, frame_prior)
            terms = neti_loss(x, recons, q, self.prior if frame_prior is None else frame_prior, c.sigma, c.kl_weight,
                              observed_normals(x) if c.masked_likelihood else None, c.kl_per_pixel)
            loss1 = terms["loss"].mean()
            out["kl"], out["recon"] = terms["kl"].mean().detach(), terms["recon"].mean().detach()
            if valid.any():
                ce = torch.nn.functional.cross_entropy(logits, label, ignore_index=IGNORE)
                loss1 = loss1 + c.ce_weight * ce
                out["ce"] = ce.detach()
            pseudo = q.detach().argmax(1)
        pseudo = self.polyline_region(pseudo.bool()).long()
        target = torch.where(valid, label, pseudo).float()
        polyline = self.polylines(batch, region)
        loss2 = l2_loss(target, self.render(polyline), c.lambda_ssim, c.lambda_mse).mean()
        out["l2"] = loss2.detach()
        if c.edge_weight > 0:
            edges = (polyline[:, 1:] - polyline[:, :-1]).pow(2).sum(-1).mean(1)
            init = self.net2.init
            reg = (edges / (init[1:] - init[:-1]).pow(2).sum(-1).mean()).mean()
            out["edge"] = reg.detach()
            loss2 = loss2 + c.edge_weight * reg
        out.update({"loss": loss1 + loss2, "net1": loss1.detach(), "net2": loss2.detach()})
        return out

    def make_optimizers(self) -> list[torch.optim.Optimizer]:
        """Adam for Net-I (``lr1``) and Net-II (``lr2``)."""
        c = self.config
        groups = [{"params": list(self.net1.encoder.parameters())},
                  {"params": list(self.net1.decoder.parameters()),
                   "lr": c.lr1 if c.decoder_lr is None else c.decoder_lr}]
        return [torch.optim.Adam(groups, lr=c.lr1), torch.optim.Adam(self.net2.parameters(), lr=c.lr2)]

    def make_schedulers(self, optimizers: list[torch.optim.Optimizer], epochs: int = 1, steps_per_epoch: int = 1,
                        full_epoch_steps: int = 1) -> list[Any]:
        """``net2_schedule: linear``: Net-II's rate x ``1 - epoch / epochs`` (stepped after each epoch); none for
        ``constant``."""
        if self.config.net2_schedule == "constant":
            return []
        return [torch.optim.lr_scheduler.LambdaLR(optimizers[1], lambda epoch: max(0.0, 1.0 - epoch / epochs))]

    @torch.no_grad()
    def predict(self, batch: dict[str, torch.Tensor], head: str | None = None) -> dict[str, Any]:
        """``head="net2"`` (default): only E2 runs; ``prob`` is the hard rendered mask (B, H, W) and
        ``polyline`` (B, T, 2) the vertices in input pixels. ``head="net1"``: ``prob`` = q(navigable).
        ``head="prior"``: ``prob`` = the Net-I prior itself (the floor every pseudo label starts from).
        ``head="init"``: Net-II's initial polyline (the prior's 0.5 level line) rendered, the same for every
        frame: where Net-II starts, which the trained E2 must not end below. ``head="geometric"``: the
        prior's 0.5 region minus the :func:`non_flat` pixels, no training: the pseudo label of a perfect
        obstacle detector on the normals, i.e. what the normals and the prior tell Net-I at best (flat
        sidewalks and terrain look like road). ``head="barrier"``: the :func:`column_runs` of the
        :func:`barrier_region` (no training): the flat ground reachable from the bottom border, the
        training-free reference of ``prior_mode: barrier``."""
        if head in (None, "net2"):
            polyline = self.polylines(batch)
            return {"prob": self.render(polyline, hard=True).float(), "polyline": polyline}
        if head == "net1":
            x = batch["normals"].float()
            return {"prob": self.net1.encode(x, self.frame_prior(self.barrier(batch))).softmax(1)[:, 1]}
        if head == "prior":
            return {"prob": self.prior.expand(batch["normals"].shape[0], *self.prior.shape).clone()}
        if head == "init":
            polyline = self.net2.init.expand(batch["normals"].shape[0], *self.net2.init.shape).clone()
            return {"prob": self.render(polyline, hard=True).float(), "polyline": polyline}
        if head == "geometric":
            region = navigable(self.prior)[None] & ~non_flat(batch["normals"].float())
            return {"prob": region.float()}
        if head == "barrier":
            return {"prob": column_runs(self.frame_region(batch)).float()}
        raise ValueError(f"psv: unknown head {head!r}; choose one of {', '.join(self.heads)}")


@dataclass(frozen=True)
class PSVOursConfig(PSVConfig):
    """"PSV-Net, ours" (``train.psvx``, which inherits every ``train.psv`` value): the paper's PSV-Net of
    :class:`PSVConfig` plus the scene departures adopted on validation (``psvnet departures``, README
    "Departures"): Net-I's per-frame barrier prior, the barrier region as an input channel of E2, and the region
    bounded by a change of colour instead of the prior's floor."""

    prior_mode: Literal["fixed", "barrier"] = "barrier"
    net2_barrier: bool = True
    barrier_floor: float = 0.0
    barrier_colour: float = 0.03
    lr1: float = 3e-3  # the paper's rates x 3, chosen on KITTI's validation frames (``psvnet tune``)
    decoder_lr: float | None = 3e-2
    lr2: float = 3e-4


class PSVOursMethod(PSVMethod):
    """"PSV-Net, ours": :class:`PSVMethod` with :class:`PSVOursConfig`'s defaults; reported beside the
    paper-faithful ``psv`` wherever PSV-Net appears."""

    name = "psvx"
    Config = PSVOursConfig
    params_from = "psv"
