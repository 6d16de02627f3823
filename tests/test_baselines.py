"""Baselines SNE-RoadSeg and OFF-Net: architectures, parameter counts, shapes, losses, training
steps, checkpoints and local ImageNet weights (issue 5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from prepared_fixture import road_scene

from psvdata.config import to_dict
from psvdata.errors import ConfigError, DataError
from psvnet.checkpoint import load_method, save_checkpoint
from psvnet.methods import build_method
from psvnet.methods.off import OFFNetMethod
from psvnet.methods.pixelwise import count_parameters, masked_cross_entropy
from psvnet.methods.sne import SNERoadSegMethod
from psvnet.models.off.mit import MixTransformer
from psvnet.models.off.offnet import OFFNet
from psvnet.models.sne.resnet import ResNet, load_torchvision_weights
from psvnet.models.sne.sne_roadseg import SNERoadSeg

SMALL = {"sne": {"depth": 18}, "off": {"variant": "b0"}}


def make_batch(size: tuple[int, int] = (64, 96), n: int = 2, seed: int = 0) -> dict[str, torch.Tensor]:
    """A labelled batch of synthetic road frames (the prepared-folder fixture's scene)."""
    rng = np.random.default_rng(seed)
    scenes = [road_scene(size, rng) for _ in range(n)]
    return {
        "rgb": torch.stack([torch.from_numpy(s["rgb"].transpose(2, 0, 1).astype(np.float32) / 255) for s in scenes]),
        "normals": torch.stack([torch.from_numpy(s["normals"]) for s in scenes]),
        "label": torch.stack([torch.from_numpy(s["label"].astype(np.int64)) for s in scenes]),
        "has_label": torch.ones(n, dtype=torch.bool),
    }


# --- ResNet: torchvision-compatible ---------------------------------------------------------------

@pytest.mark.parametrize(("depth", "expected"), [(18, 11_689_512), (34, 21_797_672), (50, 25_557_032),
                                                  (101, 44_549_160), (152, 60_192_808)])
def test_resnet_parameter_count_matches_torchvision(depth: int, expected: int) -> None:
    with torch.device("meta"):
        model = ResNet(depth, num_classes=1000)
    assert count_parameters(model) == expected  # torchvision's published counts


def test_resnet_uses_torchvision_names() -> None:
    with torch.device("meta"):
        keys = set(ResNet(50, num_classes=1000).state_dict())
    for key in ("conv1.weight", "bn1.running_mean", "layer1.0.conv3.weight", "layer1.0.downsample.0.weight",
                "layer1.0.downsample.1.num_batches_tracked", "layer4.2.bn3.bias", "fc.weight", "fc.bias"):
        assert key in keys
    assert len(keys) == 320  # torchvision resnet50: 53 convs, 53 BNs x 5 entries, fc weight + bias


def test_resnet_features_strides() -> None:
    model = ResNet(18).eval()
    feats = model(torch.rand(1, 3, 64, 96))
    assert [tuple(f.shape[1:]) for f in feats] == [(64, 32, 48), (64, 16, 24), (128, 8, 12), (256, 4, 6),
                                                    (512, 2, 3)]


def test_local_torchvision_weights_load_into_both_encoders(tmp_path) -> None:
    torch.manual_seed(1)
    source = ResNet(18, num_classes=1000)
    path = tmp_path / "resnet18-imagenet.pth"
    torch.save(source.state_dict(), path)
    net = SNERoadSeg(depth=18, pretrained=path)
    for encoder in (net.encoder_rgb, net.encoder_normal):
        for key, value in encoder.state_dict().items():
            assert torch.equal(value, source.state_dict()[key]), key
    method = build_method("sne", {"depth": 18, "pretrained": str(path)}, (64, 96))
    assert not torch.equal(method.net.encoder_rgb.conv1.weight, source.conv1.weight)  # deferred to training
    method.on_epoch_start(1, 2)  # a resumed run: keeps its own weights
    assert not method.pretrained_loaded
    method.on_epoch_start(0, 2)
    for encoder in (method.net.encoder_rgb, method.net.encoder_normal):
        assert torch.equal(encoder.layer4[1].bn2.running_var, source.layer4[1].bn2.running_var)
    path.unlink()  # a trained checkpoint rebuilds without the weights file
    build_method("sne", {"depth": 18, "pretrained": str(path)}, (64, 96))
    with pytest.raises(DataError, match="no such file"):
        build_method("sne", {"depth": 18, "pretrained": str(path)}, (64, 96)).on_epoch_start(0, 1)


def test_wrong_weights_files_give_clear_errors(tmp_path) -> None:
    with torch.device("meta"):
        r34 = ResNet(34, num_classes=1000).to_empty(device="cpu")
    wrong_depth = tmp_path / "resnet34.pth"
    torch.save(r34.state_dict(), wrong_depth)
    with pytest.raises(DataError, match="resnet34.pth.*ResNet-18.*missing|resnet34.pth.*ResNet-18.*unexpected"):
        load_torchvision_weights(ResNet(18), wrong_depth)
    r18 = ResNet(18).state_dict()
    r18["layer1.0.conv1.weight"] = torch.zeros(3, 3)
    bad_shape = tmp_path / "shape.pth"
    torch.save(r18, bad_shape)
    with pytest.raises(DataError, match="wrong shape keys"):
        load_torchvision_weights(ResNet(18), bad_shape)
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a torch file")
    with pytest.raises(DataError, match="garbage.pth: expected a torch state dict"):
        load_torchvision_weights(ResNet(18), garbage)
    with pytest.raises(DataError, match="no such file.*nothing is downloaded"):
        SNERoadSeg(depth=18, pretrained=tmp_path / "absent.pth")


# --- parameter counts and shapes ------------------------------------------------------------------

def test_paper_profile_parameter_counts() -> None:
    with torch.device("meta"):
        sne152 = SNERoadSeg(depth=152)
        off_b2 = OFFNet("b2")
        mit_b1, mit_b2 = MixTransformer("b1"), MixTransformer("b2")
    n_sne = count_parameters(sne152)
    assert 195e6 < n_sne < 207e6  # the paper: 201 M
    assert n_sne == 201_324_806
    assert count_parameters(mit_b1) == pytest.approx(13.1e6, abs=0.1e6)  # SegFormer's MiT-B1 encoder: 13.1 M
    assert count_parameters(mit_b2) == pytest.approx(24.2e6, abs=0.1e6)  # SegFormer's MiT-B2 encoder: 24.2 M
    n_off = count_parameters(off_b2)
    assert 24e6 < n_off < 26e6  # MiT-b2 + 256-channel all-MLP head + gate: 24.7 M


def test_parameter_count_is_printed(capsys) -> None:
    method = build_method("off", {"variant": "b0"}, (64, 96))
    assert method.n_parameters == count_parameters(method.net) == 3_714_691
    assert capsys.readouterr().out == "off: OFF-Net MiT-b0 (from scratch), 3.71 M parameters, input 64x96\n"


@pytest.mark.parametrize("size", [(384, 1248), (704, 1280)])
@pytest.mark.parametrize("variant", ["small", "paper"])
def test_logit_shapes_at_paper_sizes(size: tuple[int, int], variant: str) -> None:
    h, w = size
    with torch.device("meta"):  # shapes only, no arithmetic
        sne = SNERoadSeg(depth=18 if variant == "small" else 152)
        off = OFFNet("b0" if variant == "small" else "b2")
        rgb, normals = torch.empty(2, 3, h, w), torch.empty(2, 3, h, w)
        assert tuple(sne(rgb, normals).shape) == (2, 2, h, w)
        assert tuple(off(rgb, normals).shape) == (2, 2, math.ceil(h / 4), math.ceil(w / 4))


@pytest.mark.parametrize("size", [(64, 96), (50, 78)])  # 50x78: sides not multiples of 32
def test_small_variants_compute_finite_logits(size: tuple[int, int]) -> None:
    torch.manual_seed(0)
    batch = make_batch(size)
    for name in ("sne", "off"):
        method = build_method(name, SMALL[name], size).eval()
        prob = method.predict(batch)["prob"]
        assert prob.shape == (2, *size) and prob.dtype == torch.float32
        assert torch.isfinite(prob).all() and (prob >= 0).all() and (prob <= 1).all()


def test_unfused_normal_stream_and_fused_rgb_stream() -> None:
    """Changing the normals changes the output (fusion); the normal stream ignores the RGB."""
    torch.manual_seed(0)
    net = SNERoadSeg(depth=18).eval()
    rgb, normals = torch.rand(1, 3, 64, 64), torch.rand(1, 3, 64, 64) * 2 - 1
    with torch.no_grad():
        out = net(rgb, normals)
        assert not torch.allclose(out, net(rgb, -normals))
        fused = net.encode(rgb, normals)
        normal_only = net.encoder_normal.features(normals)
        rgb_only = net.encoder_rgb.stem(rgb)
    assert torch.allclose(fused[0], rgb_only + normal_only[0], atol=1e-6)


def test_offnet_gate_formula() -> None:
    """The fused stage-1 map is (1 + a) rgb + (2 - a) normal with a = sigmoid(Linear(rgb + normal))."""
    torch.manual_seed(0)
    net = OFFNet("b0").eval()
    rgb, normals = torch.rand(1, 3, 32, 48), torch.rand(1, 3, 32, 48) * 2 - 1
    seen = {}
    net.encoder.stages[1].register_forward_pre_hook(lambda m, args: seen.setdefault("x", args[0]))
    with torch.no_grad():
        net(rgb, normals)
        stage1 = net.encoder.stages[0]
        tr, hw = stage1.tokens(rgb)
        tn, _ = stage1.tokens(normals)
        a = torch.sigmoid(net.gate(tr + tn))
    expected = ((1 + a) * tr + (2 - a) * tn).transpose(1, 2).reshape(1, -1, *hw)
    assert torch.allclose(seen["x"], expected, atol=1e-5)


def test_shape_errors_are_clear() -> None:
    net = SNERoadSeg(depth=18)
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        net(torch.rand(1, 3, 32, 32), torch.rand(1, 1, 32, 32))


# --- losses, interface ----------------------------------------------------------------------------

def test_masked_cross_entropy_hand_case() -> None:
    logits = torch.zeros(1, 2, 1, 3)
    logits[0, 1, 0, 0] = math.log(3.0)  # p(1) = 3/4 at pixel 0
    label = torch.tensor([[[1, 0, 255]]])
    expected = (-math.log(0.75) + -math.log(0.5)) / 2
    assert masked_cross_entropy(logits, label).item() == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("name", ["sne", "off"])
def test_batch_without_labels_gives_zero_loss_that_backprops(name: str) -> None:
    torch.manual_seed(0)
    method = build_method(name, SMALL[name], (64, 96))
    batch = make_batch()
    batch["has_label"] = torch.zeros(2, dtype=torch.bool)  # labels present but not exposed
    loss = method(batch, 0)["loss"]
    assert loss.item() == 0.0
    loss.backward()
    grads = [p.grad for p in method.parameters() if p.grad is not None]
    assert grads and all(torch.count_nonzero(g) == 0 for g in grads)
    batch["has_label"] = torch.tensor([True, False])
    one = method(batch, 0)["loss"].item()
    assert one > 0


def test_offnet_trains_against_quarter_size_label() -> None:
    method = build_method("off", SMALL["off"], (8, 8))
    label = torch.tensor([[[1, 1, 0, 0, 255, 255, 1, 0]] * 8])
    down = method.target(label, (2, 2))
    assert down.tolist() == [[[1, 255], [1, 255]]]  # nearest: rows/cols 0 and 4


def test_interface_settings() -> None:
    for name in ("sne", "off"):
        method = build_method(name, SMALL[name], (64, 96))
        assert method.trains_on(0.0) == "none"
        assert method.trains_on(0.01) == method.trains_on(1.0) == "labelled"
        (opt,) = method.make_optimizers()
        assert isinstance(opt, torch.optim.SGD)
        group = opt.param_groups[0]
        base = 3e-3  # the published SGD 1e-3 x 3, the demo's tuned rate (psvnet tune)
        assert (group["lr"], group["momentum"], group["weight_decay"]) == (base, 0.9, 5e-4)
        assert sum(p.numel() for p in group["params"]) == count_parameters(method)
        (sched,) = method.make_schedulers([opt])
        lrs = []
        for _ in range(51):
            lrs.append(opt.param_groups[0]["lr"])
            opt.step()
            sched.step()
        assert lrs[24] == pytest.approx(base) and lrs[25] == pytest.approx(0.9 * base)
        assert lrs[50] == pytest.approx(0.81 * base)
        for steps_per_epoch in (1, 12):  # a 1 % run of one frame and a 100 % run of 12 steps an epoch
            (opt,) = method.make_optimizers()
            (sched,) = method.make_schedulers([opt], steps_per_epoch=steps_per_epoch, full_epoch_steps=12)
            path = {}
            for epoch in range(320 // steps_per_epoch):
                path[epoch * steps_per_epoch] = opt.param_groups[0]["lr"]
                opt.step()
                sched.step()
            assert path[288] == pytest.approx(base) and path[300] == pytest.approx(0.9 * base)  # 25 epochs of 12 steps
    assert isinstance(build_method("sne", {}, (64, 96)), SNERoadSegMethod)
    assert isinstance(build_method("off", {}, (64, 96)), OFFNetMethod)
    with pytest.raises(ConfigError, match="unknown keys"):
        build_method("sne", {"layers": 18}, (64, 96))
    with pytest.raises(ConfigError, match="depth"):
        build_method("sne", {"depth": 20}, (64, 96))
    with pytest.raises(ConfigError, match="variant"):
        build_method("off", {"variant": "b5"}, (64, 96))


def test_imagenet_normalisation_inside_method() -> None:
    torch.manual_seed(0)
    a = build_method("off", {"variant": "b0"}, (32, 32)).eval()
    b = build_method("off", {"variant": "b0", "rgb_norm": "none"}, (32, 32)).eval()
    b.load_state_dict(a.state_dict())
    batch = make_batch((32, 32), n=1)
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    standardised = {**batch, "rgb": (batch["rgb"] - mean) / std}
    assert torch.allclose(a.predict(batch)["prob"], b.predict(standardised)["prob"], atol=1e-5)


# --- training and checkpoints ---------------------------------------------------------------------

@pytest.mark.parametrize("name", ["sne", "off"])
def test_few_sgd_steps_reduce_the_loss(name: str) -> None:
    torch.manual_seed(0)
    method = build_method(name, SMALL[name], (48, 64))
    batch = make_batch((48, 64))
    (opt,) = method.make_optimizers()
    losses = []
    for _ in range(6):
        loss = method(batch, 0)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert all(math.isfinite(v) for v in losses)
    assert losses[-1] < 0.9 * losses[0], losses


@pytest.mark.parametrize("name", ["sne", "off"])
def test_checkpoint_round_trip_gives_identical_probs(name: str, tmp_path) -> None:
    torch.manual_seed(0)
    method = build_method(name, SMALL[name], (64, 96))
    batch = make_batch()
    (opt,) = method.make_optimizers()
    loss = method(batch, 0)["loss"]  # one step so BN statistics and weights are not the init ones
    loss.backward()
    opt.step()
    method.eval()
    before = method.predict(batch)["prob"]
    path = tmp_path / f"{name}.pt"
    save_checkpoint(path, {"method": name, "method_params": to_dict(method.config), "input_size": [64, 96],
                           "prior": None, "train_config": {}, "dataset": "tiny", "label_fraction": 1.0,
                           "epoch": 1, "state_dict": method.state_dict(), "optimizers": [opt.state_dict()],
                           "schedulers": [], "rng": None})
    loaded, ckpt = load_method(path, expect_method=name)
    assert type(loaded) is type(method) and loaded.config == method.config and not loaded.training
    assert torch.equal(loaded.predict(batch)["prob"], before)
