"""PSV-Net's scene departures: the barrier region, Net-I's per-frame prior, the per-stage diagnostics."""

from __future__ import annotations

import numpy as np
import torch

from psvnet.diagnose import Diagnostics
from psvnet.losses import categorical_kl, l2_loss
from psvnet.methods import build_method
from psvnet.methods.psv import barrier_region, bridge_gaps, colour_barrier, column_runs, column_tops, seed_zone

SIZE = (24, 80)
TINY = {"vertices": 8, "net1_base": 4, "net1_levels": 2, "net2_base": 2, "gcn_hidden": 8, "gcn_blocks": 1}
WALL = (-0.7, 0.0, -0.7)  # a normal 45 degrees from vertical: non-flat


def _flat(n: int = 1) -> torch.Tensor:
    normals = torch.zeros((n, 3, *SIZE))
    normals[:, 1] = -1.0
    return normals


def _prior() -> torch.Tensor:
    prior = torch.full(SIZE, 0.3)
    prior[12:, 20:60] = 0.8
    return prior


def _missing(normals: torch.Tensor, rows: int) -> None:
    normals[:, :, :rows] = torch.tensor([0.0, 0.0, -1.0])[:, None, None]  # SNE's "no depth" normal


def test_the_barrier_region_stops_at_a_kerb_and_ignores_a_noisy_pixel() -> None:
    normals = _flat()
    _missing(normals, 3)
    normals[0, :, 3:, 18] = torch.tensor(WALL)[:, None]  # a kerb face left of the road, top to bottom
    normals[0, :, 18, 45] = torch.tensor(WALL)  # one noisy normal inside the road
    region = barrier_region(normals, _prior(), floor=0.2, dilate=0)[0].numpy()
    assert not region[:, :19].any()  # beyond the kerb: not reachable from the seeds (bottom rows, prior >= 0.5)
    assert region[3:, 19:].all()  # this side: all ground, the noisy pixel filled in
    assert not region[:3].any()  # missing depth is no ground
    floored = barrier_region(normals, torch.where(_prior() > 0.5, 0.8, 0.1), floor=0.2, dilate=0)[0].numpy()
    assert floored.sum() == 12 * 40 and floored[12:, 20:60].all()  # a flush edge: the prior's floor bounds it
    closed = barrier_region(normals, _prior(), floor=0.2, dilate=1)[0].numpy()
    assert not closed[:, :20].any() and closed[3:, 20:].all()  # dilated once, the kerb is three columns wide


def test_a_gap_in_the_kerb_lets_the_region_through_unless_the_barrier_is_dilated() -> None:
    normals = _flat()
    _missing(normals, 3)
    normals[0, :, 3::2, 18] = torch.tensor(WALL)[:, None]  # a kerb seen every other row (a coarse scan)
    open_ = barrier_region(normals, _prior(), dilate=0)[0].numpy()
    closed = barrier_region(normals, _prior(), dilate=1)[0].numpy()
    assert open_[:, :18].any() and not closed[:, :18].any()


def _trail(n: int = 1) -> torch.Tensor:
    """(n, 3, H, W) RGB: brown ground in columns 25-54, green verge elsewhere, flush (no normal changes)."""
    rgb = torch.empty((n, 3, *SIZE))
    rgb[:] = torch.tensor([0.30, 0.45, 0.20])[:, None, None]  # verge
    rgb[:, :, :, 25:55] = torch.tensor([0.50, 0.38, 0.25])[:, None, None]  # trail
    return rgb


def test_a_colour_change_bounds_the_region_where_the_normals_are_flush() -> None:
    normals, rgb = _flat(), _trail()
    rgb[0, :, 16:, 30:40] *= 0.4  # a shadow on the trail: darker, the same chromaticity
    rgb[0, :, 5, 60] = torch.tensor([0.50, 0.38, 0.25])  # one trail-coloured pixel in the verge: no region
    prior = torch.where(_prior() > 0.5, 0.8, 0.3)
    flush = barrier_region(normals, prior, floor=0.0, dilate=0)[0].numpy()
    bounded = barrier_region(normals, prior, floor=0.0, dilate=0, rgb=rgb, colour=0.03)[0].numpy()
    assert flush.all()  # the normals alone see no edge: the whole frame is reached
    assert bounded[:, 25:55].all() and not bounded[:, :25].any() and not bounded[:, 55:].any()
    zone = seed_zone(prior.numpy())
    assert zone.sum() == 2 * 40 and zone[-2:, 20:60].all()  # the bottom 10 % of the rows in the prior's region
    speckle = torch.zeros((1, 3, *SIZE)) + torch.tensor([0.50, 0.38, 0.25])[:, None, None]
    speckle[0, :, 8, 8] = torch.tensor([0.30, 0.45, 0.20])  # one odd pixel is no barrier (opening)
    assert not colour_barrier(speckle, zone, 0.03).any()
    assert colour_barrier(rgb, zone, 0.2).sum() == 0  # a threshold above the colours' distance (0.13): no edge


def test_barrier_colour_makes_psv_read_the_rgb_for_its_region() -> None:
    prior = _prior().numpy()
    coloured = build_method("psv", {**TINY, "prior_mode": "barrier", "net2_barrier": True, "barrier_colour": 0.03},
                            SIZE, prior).eval()
    plain = build_method("psv", {**TINY, "prior_mode": "barrier", "net2_barrier": True}, SIZE, prior).eval()
    batch = {"normals": _flat(), "rgb": _trail()}
    assert coloured.required_inputs() == coloured.required_inputs("barrier") == ("rgb", "normals")
    assert coloured.required_inputs("net1") == ("rgb", "normals") and coloured.required_inputs("prior") == ("normals",)
    assert plain.required_inputs() == ("normals",) and plain.required_inputs("barrier") == ("normals",)
    region = coloured.barrier(batch)[0]
    assert region[:, 25:55].all() and not region[:, :25].any()  # the floor (0.2 of a 0.3 prior) keeps the verge
    assert plain.barrier(batch)[0][:, :25].any()
    assert coloured.predict(batch, head="barrier")["prob"][0].bool().equal(column_runs(region[None])[0])


def test_the_fixed_prior_is_the_paper_and_the_barrier_prior_follows_the_frame() -> None:
    prior = _prior().numpy()
    paper = build_method("psv", TINY, SIZE, prior).eval()
    ours = build_method("psv", {**TINY, "prior_mode": "barrier"}, SIZE, prior).eval()
    normals = _flat(2)
    normals[0, :, :, 15] = torch.tensor(WALL)[:, None]
    normals[1, :, :, 65] = torch.tensor(WALL)[:, None]
    assert paper.barrier({"normals": normals}) is None and paper.frame_prior(None) is None
    frame_prior = ours.frame_prior(ours.barrier({"normals": normals}))
    assert frame_prior.shape == (2, *SIZE) and not torch.equal(frame_prior[0], frame_prior[1])
    assert frame_prior[0, 20, 40] > 0.9 and frame_prior[0, 20, 10] < 0.1 and frame_prior[1, 20, 70] < 0.1
    # Net-I's logit offsets are its frame's prior's log-odds (the paper's fixed prior without the departure)
    offsets = ours.net1.offsets(frame_prior)
    assert torch.allclose(offsets[:, 1] - offsets[:, 0], torch.logit(frame_prior), atol=1e-4)
    assert torch.allclose(paper.net1.offsets(paper.prior), paper.net1.prior_logits)
    batch = {"normals": normals, "rgb": torch.zeros((2, 3, *SIZE)), "label": torch.full((2, *SIZE), 255),
             "has_label": torch.zeros(2, dtype=torch.bool), "index": torch.arange(2)}
    losses = ours(batch, epoch=0)
    q = ours.net1.encode(normals, frame_prior).softmax(1)
    assert torch.allclose(losses["kl"], categorical_kl(q, frame_prior).mean(), atol=1e-6)  # KL to the frame's prior
    assert not torch.allclose(losses["kl"], categorical_kl(q, ours.prior).mean(), atol=1e-3)


def test_a_per_frame_kl_equals_the_kl_of_each_frame() -> None:
    q = torch.rand((2, 2, *SIZE)).softmax(1)
    priors = torch.rand((2, *SIZE)) * 0.9 + 0.05
    both = categorical_kl(q, priors)
    assert torch.allclose(both[0], categorical_kl(q[:1], priors[0])[0])
    assert torch.allclose(both[1], categorical_kl(q[1:], priors[1])[0])


def test_temperature_flattens_the_prior_and_keeps_its_half_level_line() -> None:
    prior = _prior().numpy()
    warm = build_method("psv", {**TINY, "prior_temperature": 2.0}, SIZE, prior)
    cold = build_method("psv", TINY, SIZE, prior)
    assert torch.equal(warm.prior > 0.5, cold.prior > 0.5) and torch.equal(warm.net2.init, cold.net2.init)
    assert float(warm.prior.max()) < float(cold.prior.max()) and float(warm.prior.min()) > float(cold.prior.min())


def test_the_stage_table_shows_where_the_frame_dependence_is_lost() -> None:
    prior = np.full(SIZE, 0.3, np.float32)
    prior[12:, 55:] = 0.8  # the road is always on the right; its left edge moves from frame to frame
    method = build_method("psv", {**TINY, "prior_mode": "barrier"}, SIZE, prior).eval()
    normals, label = _flat(3), torch.zeros((3, *SIZE), dtype=torch.int64)
    for k, kerb in enumerate((30, 40, 50)):
        normals[k, :, :, kerb] = torch.tensor(WALL)[:, None]
        label[k, :, kerb + 1:] = 1
    batch = {"normals": normals, "rgb": torch.zeros((3, 3, *SIZE)), "label": label,
             "has_label": torch.ones(3, dtype=torch.bool), "index": torch.arange(3)}
    diagnostics = Diagnostics(method)
    diagnostics.add(batch, method.predict(batch)["prob"])
    stages = diagnostics.result()["stages"]
    assert list(stages) == ["prior", "geometric", "barrier", "frame_prior", "net1", "net2_target", "net2"]
    assert stages["prior"]["pairwise_iou"] == 1.0 and stages["geometric"]["pairwise_iou"] == 1.0
    assert stages["barrier"]["pairwise_iou"] < 0.8 and stages["barrier"]["iou"] > 0.9 > 0.6 > stages["prior"]["iou"]
    assert stages["frame_prior"]["pairwise_iou"] < 0.8  # the frame's geometry reaches Net-I's prior


def test_bridge_gaps_closes_short_vertical_gaps_only() -> None:
    column = torch.zeros((1, 12, 1), dtype=torch.bool)
    column[0, [1, 2, 5, 6, 7, 11]] = True  # gaps of 2 rows (3-4) and 3 rows (8-10); rows 0 and none below 11 open
    assert bridge_gaps(column, 0).equal(column)
    two = bridge_gaps(column, 2)[0, :, 0].tolist()
    assert two == [False, True, True, True, True, True, True, True, False, False, False, True]
    three = bridge_gaps(column, 3)[0, :, 0]
    assert three[1:].all() and not three[0]  # a gap open to the border is never bridged


def test_column_tops_follow_the_region_top_and_fall_to_the_bottom_in_empty_columns() -> None:
    region = torch.zeros((1, *SIZE), dtype=torch.bool)
    region[0, 10:, :40] = True
    region[0, 16:, 40:70] = True  # columns 70-79 are empty
    xs = torch.tensor([0.0, 39.4, 40.0, 69.0, 75.0])
    tops = column_tops(region, xs)[0]
    assert tops[:, 0].equal(xs)
    assert tops[:, 1].tolist() == [9.5, 9.5, 15.5, 15.5, SIZE[0] - 0.5]


def test_net2_starts_from_the_frames_barrier_outline_under_net2_init_barrier() -> None:
    prior = _prior().numpy()
    fixed = build_method("psv", {**TINY, "prior_mode": "barrier"}, SIZE, prior).eval()
    framed = build_method("psv", {**TINY, "prior_mode": "barrier", "net2_init": "barrier"}, SIZE, prior).eval()
    normals = _flat(2)
    normals[0, :, 14, :] = torch.tensor(WALL)[:, None]  # a kerb across row 14 in frame 0 only
    region = framed.barrier({"normals": normals})
    start = framed.start_vertices(region)
    expected = column_tops(column_runs(region), framed.net2.init[:, 0])
    assert start.equal(expected) and fixed.start_vertices(region) is None
    assert (start[0, :, 1] == 15.5).all() and (start[1, :, 1] == -0.5).all()  # below the dilated kerb; the top
    for gcn in (framed.net2.gcn1, framed.net2.gcn2):  # zero offsets: Net-II's output is its start
        torch.nn.init.zeros_(gcn.out.w0.weight), torch.nn.init.zeros_(gcn.out.w1.weight)
    batch = {"normals": normals, "rgb": torch.zeros((2, 3, *SIZE))}
    assert torch.allclose(framed.predict(batch)["polyline"], expected)
    assert framed.required_inputs() == ("normals",)
    rgb = build_method("psv", {**TINY, "net2_init": "barrier", "net2_input": "rgb"}, SIZE, prior)
    assert rgb.required_inputs() == ("rgb", "normals") and rgb.reads_barrier and rgb.frame_prior(region) is None


def test_the_learned_column_start_begins_near_the_prior_line_and_learns_each_frames_kerb() -> None:
    torch.manual_seed(0)
    learned = build_method("psv", {**TINY, "net2_init": "columns"}, SIZE, _prior().numpy())
    normals = _flat(2)
    normals[0, :, 6, :] = torch.tensor(WALL)[:, None]  # frame 0: the ground ends at row 7, frame 1 at row 17
    normals[1, :, 16, :] = torch.tensor(WALL)[:, None]
    start = learned.net2.column_start
    untrained = start(normals, learned.net2.ife(normals)).detach()
    inner = slice(2, 6)  # the vertices inside the prior's 0.5 region (its line at y = 11.5)
    assert torch.allclose(untrained[0], untrained[1]) and (untrained[:, inner] - 11.5).abs().max() < 0.5
    assert learned.required_inputs() == ("normals",) and learned.start_vertices(None) is None
    target = torch.zeros((2, *SIZE))
    target[0, 7:], target[1, 17:] = 1.0, 1.0
    optimiser = torch.optim.Adam(learned.net2.parameters(), lr=5e-3)
    for _ in range(150):
        loss = l2_loss(target, learned.render(learned.net2(normals)[-1]), 0.8, 0.2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    ys = learned.net2(normals)[-1][:, 1:-1, 1].detach()
    assert (ys[0] - 6.5).abs().max() < 1.0 and (ys[1] - 16.5).abs().max() < 1.0  # each frame's own edge
    fixed = build_method("psv", TINY, SIZE, _prior().numpy())
    assert fixed.net2.column_start is None


def test_net2_barrier_feeds_e2_the_frames_barrier_region_as_a_fourth_channel() -> None:
    prior = _prior().numpy()
    seeing = build_method("psv", {**TINY, "prior_mode": "barrier", "net2_barrier": True}, SIZE, prior).eval()
    normals = _flat(2)
    normals[0, :, 14, :] = torch.tensor(WALL)[:, None]  # a kerb across row 14 in frame 0 only
    batch = {"normals": normals, "rgb": torch.zeros((2, 3, *SIZE))}
    image = seeing.net2_image(batch)
    region = column_runs(seeing.barrier({"normals": normals}))
    assert image.shape == (2, 4, *SIZE) and image[:, :3].equal(normals) and image[:, 3].bool().equal(region)
    assert not image[0, 3, :15].any() and image[1, 3].all()  # frame 0 stops below the kerb, frame 1 is all ground
    assert seeing.net2.ife.stage0[0][0].in_channels == 4 and seeing.reads_barrier
    rgb = build_method("psv", {**TINY, "net2_input": "rgb", "net2_barrier": True}, SIZE, prior)
    assert rgb.required_inputs() == ("rgb", "normals") and rgb.net2_image(batch).shape[1] == 4
    paper = build_method("psv", TINY, SIZE, prior)
    assert paper.net2_image(batch).equal(normals) and not paper.reads_barrier


def test_the_linear_net2_schedule_decays_only_net2s_rate_to_one_epoch_share() -> None:
    prior = _prior().numpy()
    method = build_method("psv", {**TINY, "net2_schedule": "linear"}, SIZE, prior)
    net1, net2 = method.make_optimizers()
    (schedule,) = method.make_schedulers([net1, net2], epochs=4)
    rates = []
    for epoch in range(4):
        method.on_epoch_start(epoch, 4)
        rates.append((net1.param_groups[0]["lr"], net2.param_groups[0]["lr"]))
        net1.step(), net2.step()
        schedule.step()
    lr1, lr2 = method.config.lr1, method.config.lr2
    assert [r[0] for r in rates] == [lr1] * 4
    assert [round(r[1] / lr2, 6) for r in rates] == [1.0, 0.75, 0.5, 0.25]
    assert build_method("psv", TINY, SIZE, prior).make_schedulers([net1, net2]) == []
