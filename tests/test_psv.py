"""PSV-Net: losses, Net-I, Net-II (IFE, GCN), the method's schedule, supervision and prediction."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from psvdata.errors import ConfigError
from psvnet.losses import categorical_kl, l2_loss, neti_loss, ssim
from psvnet.methods import build_method
from psvnet.models.psv.gcn import GraphConv, chain_neighbour_sum
from psvnet.models.psv.netii import NetII, initial_polyline, sample_features
from psvnet.models.psv.vgg import VGG16P2M

SIZE = (32, 64)


def _prior(size: tuple[int, int] = SIZE) -> np.ndarray:
    prior = np.full(size, 0.1, np.float32)
    prior[size[0] // 2:, size[1] // 4: 3 * size[1] // 4] = 0.9
    return prior


def _batch(b: int = 2, size: tuple[int, int] = SIZE, labelled: bool = False) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    label = torch.zeros(b, *size, dtype=torch.int64)
    label[:, size[0] // 2:] = 1
    return {"normals": torch.nn.functional.normalize(torch.randn(b, 3, *size, generator=g), dim=1),
            "rgb": torch.rand(b, 3, *size, generator=g), "label": label if labelled else torch.full_like(label, 255),
            "has_label": torch.full((b,), labelled), "index": torch.arange(b)}


# --- losses --------------------------------------------------------------------------------------
def test_ssim_of_constant_images_is_analytic() -> None:
    a, b = torch.full((1, 20, 20), 0.2), torch.full((1, 20, 20), 0.7)
    c1 = 0.01 ** 2
    expected = (2 * 0.2 * 0.7 + c1) / (0.2 ** 2 + 0.7 ** 2 + c1)  # variances vanish: only the luminance term
    assert ssim(a, b).item() == pytest.approx(expected, rel=1e-4)
    x = torch.rand(2, 24, 30, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(ssim(x, x), torch.ones(2))
    assert (ssim(x, 1 - x) < 0).all()


def test_l2_loss_weights() -> None:
    target = torch.zeros(1, 16, 16)
    target[:, 8:] = 1
    assert l2_loss(target, target).item() == pytest.approx(0.0, abs=1e-6)
    render = torch.full_like(target, 0.5)
    s = ssim(target, render).item()
    assert l2_loss(target, render).item() == pytest.approx(0.8 * (1 - s) / 2 + 0.2 * 0.25, rel=1e-5)


def test_categorical_kl_is_analytic() -> None:
    prior = torch.full((2, 2), 0.2)
    q = torch.zeros(1, 2, 2, 2)
    q[:, 1], q[:, 0] = 0.5, 0.5
    expected = 0.5 * math.log(0.5 / 0.8) + 0.5 * math.log(0.5 / 0.2)
    assert torch.allclose(categorical_kl(q, prior), torch.full((1, 2, 2), expected))
    q2 = torch.stack([1 - prior, prior])[None]
    assert categorical_kl(q2, prior).abs().max() < 1e-6


def test_neti_loss_matches_the_formula() -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(1, 3, 4, 5, generator=g)
    recons = torch.randn(2, 1, 3, 4, 5, generator=g)
    q = torch.softmax(torch.randn(1, 2, 4, 5, generator=g), 1)
    prior = torch.full((4, 5), 0.3)
    sigma, j = 0.3, 20
    out = neti_loss(x, recons, q, prior, sigma, kl_weight=0.5)
    kl = categorical_kl(q, prior).sum() / j
    rec = sum(((x - recons[k]) ** 2).sum() + j / 2 * math.log(sigma ** 2) for k in range(2)) / (2 * 2 * j * sigma ** 2)
    assert out["loss"].item() == pytest.approx((0.5 * kl + rec).item(), rel=1e-5)


# --- networks ------------------------------------------------------------------------------------
def test_vgg_returns_four_levels_at_strides_4_to_32() -> None:
    ife = VGG16P2M(3, base=2)
    maps = ife(torch.zeros(1, 3, 64, 128))
    assert [tuple(m.shape[-2:]) for m in maps] == [(16, 32), (8, 16), (4, 8), (2, 4)]
    assert [m.shape[1] for m in maps] == [8, 16, 32, 64] == list(ife.channels)


def test_chain_graph_convolution() -> None:
    f = torch.arange(5.0).view(1, 5, 1)
    assert chain_neighbour_sum(f).flatten().tolist() == [1.0, 2.0, 4.0, 6.0, 3.0]
    conv = GraphConv(1, 1)
    with torch.no_grad():
        conv.w0.weight.fill_(2.0)
        conv.w0.bias.fill_(0.5)
        conv.w1.weight.fill_(-1.0)
    assert conv(f).flatten().tolist() == [0.5 + 0 - 1, 0.5 + 2 - 2, 0.5 + 4 - 4, 0.5 + 6 - 6, 0.5 + 8 - 3]


def test_sample_features_reads_the_right_pixel() -> None:
    fmap = torch.arange(12.0).view(1, 1, 3, 4)  # value = 4 * row + col
    verts = torch.tensor([[[2.0, 1.0], [0.0, 0.0]]])  # (x, y) pixel centres
    feats = sample_features([fmap], verts, (3, 4))
    assert feats[0, :, 0].tolist() == pytest.approx([6.0, 0.0], abs=1e-5)
    assert feats.shape == (1, 2, 3)  # one channel + 2 coordinates


def test_initial_polyline_follows_the_prior_level_line() -> None:
    prior = np.zeros((10, 20), np.float32)
    prior[6:] = 0.8
    prior[3:, :5] = 0.8
    init = initial_polyline(5, (10, 20), prior)
    assert init[:, 0].tolist() == pytest.approx(np.linspace(-0.5, 19.5, 5).tolist())
    assert init[:, 1].tolist() == [2.5, 2.5, 5.5, 5.5, 5.5]  # x = 4.5 rounds to column 4
    flat = initial_polyline(4, (9, 20), None)
    assert (flat[:, 1] == 5.5).all()


def test_netii_moves_twice_and_keeps_end_x_on_the_borders() -> None:
    torch.manual_seed(0)
    init = initial_polyline(8, SIZE, _prior())
    net = NetII(3, SIZE, init, base=2, hidden=8, blocks=1)
    with torch.no_grad():
        net.gcn1.out.w0.bias.fill_(0.3)  # a large move: clamps must hold
    v1, v2 = net(torch.randn(2, 3, *SIZE))
    assert v1.shape == v2.shape == (2, 8, 2)
    assert not torch.allclose(v1, v2)
    assert torch.equal(v2[:, [0, -1], 0], init[[0, -1], 0].expand(2, 2))
    assert (v2[..., 1] >= -0.5).all() and (v2[..., 1] <= SIZE[0] - 0.5).all()
    assert (v2[:, 1:, 0] > v2[:, :-1, 0]).all()  # the chain never folds over itself


# --- the method ----------------------------------------------------------------------------------
def _method(**params: object):
    torch.manual_seed(0)
    defaults = {"vertices": 8, "net1_base": 4, "net1_levels": 2, "net2_base": 2, "gcn_hidden": 8, "gcn_blocks": 1}
    return build_method("psv", {**defaults, **params}, SIZE, _prior())


def test_prior_is_required_and_checked() -> None:
    with pytest.raises(ConfigError, match="prior"):
        build_method("psv", {}, SIZE, None)
    with pytest.raises(ConfigError, match="does not match"):
        build_method("psv", {}, SIZE, _prior((16, 64)))
    with pytest.raises(ConfigError, match="unknown keys"):
        build_method("psv", {"vertexes": 3}, SIZE, _prior())


def test_net1_starts_at_the_prior_and_freezes_on_schedule() -> None:
    method = _method(freeze_net1_at=0.5, gumbel_start=1.0, gumbel_end=0.5)  # 2 of 4 epochs
    q = method.predict(_batch(), head="net1")["prob"]
    # the U-Net's output is added to the prior's log-odds: q departs from the prior, but on its side
    assert ((q > 0.5) == torch.from_numpy(_prior() > 0.5)).float().mean() > 0.7
    prior = method.predict(_batch(), head="prior")["prob"]
    assert prior.shape == q.shape and torch.equal(prior[0], torch.from_numpy(_prior()))
    with pytest.raises(ValueError, match="unknown head"):
        method.predict(_batch(), head="net3")
    assert method.net1_epochs(4) == 2 and method.net1_epochs(1) == 1 and method.net1_epochs(30) == 15
    method.on_epoch_start(0, 4)
    assert method.gumbel_temperature == pytest.approx(1.0) and not method.net1_frozen
    method.on_epoch_start(1, 4)
    assert method.gumbel_temperature == pytest.approx(0.5) and not method.net1_frozen
    losses = method(_batch(), 1)
    assert set(losses) >= {"loss", "net1", "net2", "kl", "recon", "l2", "edge"} and losses["net1"] != 0
    method.on_epoch_start(2, 4)
    assert method.net1_frozen and all(not p.requires_grad for p in method.net1.parameters())
    losses = method(_batch(), 2)
    assert losses["net1"].item() == 0.0 and "kl" not in losses
    losses["loss"].backward()
    assert all(p.grad is None for p in method.net1.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in method.net2.parameters())


def test_short_net1_schedule_warns() -> None:
    method = _method(freeze_net1_at=0.5)
    assert method.schedule_warnings(24, 15) == []  # 12 epochs x 15 steps = 180 Net-I steps
    warning = method.schedule_warnings(6, 15)  # 3 x 15 = 45 < 100
    assert len(warning) == 1 and "45 optimiser steps" in warning[0]
    with pytest.raises(ConfigError, match="freeze_net1_at"):
        _method(freeze_net1_at=0.0)


def test_labelled_frames_supervise_both_nets() -> None:
    method = _method(edge_weight=0.0)
    method.on_epoch_start(0, 2)
    torch.manual_seed(1)
    labelled = method(_batch(labelled=True), 0)
    assert "ce" in labelled and labelled["ce"] > 0
    torch.manual_seed(1)
    unlabelled = method(_batch(labelled=False), 0)
    assert "ce" not in unlabelled
    # Net-II's target on labelled frames is the GT, not the pseudo label
    batch = _batch(labelled=True)
    polyline = method.net2(method.net2_image(batch))[-1]
    expected = l2_loss(batch["label"].float(), method.render(polyline)).mean()
    assert labelled["net2"].item() == pytest.approx(expected.item(), rel=1e-5)


def test_predict_heads() -> None:
    method = _method().eval()
    out = method.predict(_batch())
    assert out["prob"].shape == (2, *SIZE) and set(out["prob"].unique().tolist()) <= {0.0, 1.0}
    assert out["polyline"].shape == (2, 8, 2)
    assert torch.equal(out["prob"], method.render(out["polyline"], hard=True))
    q = method.predict(_batch(), head="net1")
    assert "polyline" not in q and ((q["prob"] > 0) & (q["prob"] < 1)).all()
    with pytest.raises(ValueError, match="head"):
        method.predict(_batch(), head="net3")
    assert method.required_inputs() == ("normals",)
    assert _method(net2_input="rgb").required_inputs() == ("rgb",)
    assert _method(net2_input="both").net2.ife.stage0[0][0].in_channels == 6


def test_triangle_mode_trains() -> None:
    method = _method(render_mode="triangles")
    method.on_epoch_start(0, 2)
    method(_batch(), 0)["loss"].backward()
    grads = [p.grad for p in method.net2.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_init_head_renders_the_initial_polyline_for_every_frame() -> None:
    method = _method().eval()
    out = method.predict(_batch(), head="init")
    assert torch.equal(out["polyline"][0], method.net2.init) and torch.equal(out["polyline"][0], out["polyline"][1])
    assert torch.equal(out["prob"], method.render(out["polyline"], hard=True))
    assert method.required_inputs("init") == ("normals",)


def test_geometric_head_is_the_prior_region_minus_the_steep_normals() -> None:
    method = _method().eval()
    h, w = SIZE
    normals = torch.tensor([0.0, -1.0, 0.0]).view(1, 3, 1, 1).repeat(1, 1, h, w)  # flat ground everywhere
    normals[:, :, h - 4:, w // 2 - 2: w // 2 + 2] = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1)  # a wall
    tilt = math.radians(15.0)  # a ramp 15 degrees off vertical: still ground (the cut is 20 degrees)
    normals[:, :, h - 4:, w // 4: w // 4 + 2] = torch.tensor([math.sin(tilt), -math.cos(tilt), 0.0]).view(1, 3, 1, 1)
    normals[:, :, h - 2:, 3 * w // 4 - 2:] = torch.tensor([0.0, 0.0, -1.0]).view(1, 3, 1, 1)  # missing depth
    prob = method.predict({"normals": normals}, head="geometric")["prob"][0]
    expected = torch.from_numpy(_prior() > 0.5)
    expected[h - 4:, w // 2 - 2: w // 2 + 2] = False  # only the wall leaves the prior's region
    assert torch.equal(prob.bool(), expected)
    assert method.required_inputs("geometric") == ("normals",)
    with pytest.raises(ValueError, match="geometric"):
        method.predict({"normals": normals}, head="nope")


def test_a_mixture_non_navigable_class_starts_at_the_prior_and_decodes_every_component() -> None:
    from psvnet.models.psv.neti import NetI
    prior = torch.from_numpy(_prior())
    net = NetI(prior, base=4, levels=2, nonnav_components=3)
    final = [m for m in net.encoder.modules() if isinstance(m, torch.nn.Conv2d)][-1]
    torch.nn.init.zeros_(final.weight)
    torch.nn.init.zeros_(final.bias)  # E1 outputs 0: q is the prior, split evenly over the 3 colours
    x = torch.nn.functional.normalize(torch.randn(2, 3, *SIZE), dim=1)
    logits, q, recons = net(x, temperature=1.0, samples=2)
    assert logits.shape == (2, 2, *SIZE) and recons.shape == (2, 2, 3, *SIZE)
    assert torch.allclose(q[:, 1], prior.clamp(1e-4, 1 - 1e-4).expand(2, *SIZE), atol=1e-6)
    assert torch.allclose(net.component_logits(x)[:, :3].softmax(1), torch.full((2, 3, *SIZE), 1 / 3), atol=1e-6)
    assert net.decoder.in_channels == 4


def test_column_runs_keep_the_first_run_from_the_bottom_of_each_column() -> None:
    from psvnet.methods.psv import column_runs
    # columns read bottom -> top: [0,1,0,1,0] (a car-free stripe ahead of an obstacle, an island behind it),
    # [0,0,1,1,1] (non-navigable bottom rows, e.g. the ego hood, then road), [1,1,1,0,0] (road, then a wall)
    mask = torch.tensor([[0, 1, 0], [1, 1, 0], [0, 1, 1], [1, 0, 1], [0, 0, 1]], dtype=torch.bool)[None]
    expected = torch.tensor([[0, 1, 0], [0, 1, 0], [0, 1, 1], [1, 0, 1], [0, 0, 1]], dtype=torch.bool)[None]
    assert torch.equal(column_runs(mask), expected)


def test_net2_learns_the_column_runs_of_the_pseudo_label_and_rejects_bad_settings(monkeypatch) -> None:
    import psvnet.methods.psv as psv
    from psvnet.methods.psv import column_runs

    seen = []
    real = psv.l2_loss
    monkeypatch.setattr(psv, "l2_loss", lambda target, render, *a: seen.append(target) or real(target, render, *a))
    batch = _batch()
    h, w = SIZE
    pseudo = torch.zeros(2, h, w, dtype=torch.bool)
    pseudo[:, h // 2:] = True
    pseudo[:, h - 6: h - 3, 10:20] = False  # Net-I cut a car out of the road ...
    pseudo[:, 4:8, 30:40] = True  # ... and found an island up in the image
    logits = torch.stack([(~pseudo).float(), pseudo.float()], 1)
    expected = pseudo.clone()
    expected[:, : h - 3, 10:20] = False
    expected[:, 4:8, 30:40] = False
    assert torch.equal(column_runs(pseudo), expected)
    for mode, target in (("columns", expected), ("pseudo", pseudo)):
        method = _method(net2_target=mode)
        method.on_epoch_start(epoch=10, epochs=10)  # Net-I frozen: the pseudo label is E1's argmax
        monkeypatch.setattr(method.net1, "encode", lambda x, prior=None: logits)
        method(batch, epoch=10)
        assert torch.equal(seen.pop().bool(), target)
    with pytest.raises(ConfigError, match="nonnav_components"):
        _method(nonnav_components=0)
    with pytest.raises(ConfigError, match="net2_target"):
        _method(net2_target="raw")
