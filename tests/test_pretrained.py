"""Pretrained encoders from local files (issue 11, item 2): torchvision ResNets into both SNE-RoadSeg
encoders, MiT / SegFormer ImageNet weights in the public key layouts into OFF-Net's encoder.

The foreign files are synthetic: tensors of a seeded model of ours under the public names, from
hand-written tables below (taken from the public sources, independent of the code under test):
torchvision ``models/resnet.py``; NVlabs SegFormer ``mmseg/models/backbones/mix_transformer.py``;
HuggingFace ``transformers/models/segformer/modeling_segformer.py``; mmsegmentation
``mmseg/models/backbones/mit.py`` and ``tools/model_converters/mit2mmseg.py``.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

from psvdata.errors import DataError
from psvnet.methods import build_method
from psvnet.models.off.mit import MixTransformer, load_mit_weights
from psvnet.models.sne.resnet import ResNet

# --- torchvision ResNet -----------------------------------------------------------------------------

# torchvision resnet18/34/50/101/152: blocks per layer, and convolutions per block (Basic 2, Bottleneck 3)
TORCHVISION_BLOCKS = {18: (2, 2, 2, 2), 34: (3, 4, 6, 3), 50: (3, 4, 6, 3), 101: (3, 4, 23, 3), 152: (3, 8, 36, 3)}


def torchvision_keys(depth: int) -> list[str]:
    """The keys of torchvision's ImageNet ``resnet{depth}`` file (saved before BatchNorm had
    ``num_batches_tracked``), written out from torchvision's module structure."""
    convs = 2 if depth < 50 else 3

    def bn(prefix: str) -> list[str]:
        return [f"{prefix}.{p}" for p in ("weight", "bias", "running_mean", "running_var")]

    keys = ["conv1.weight", *bn("bn1")]
    for i, n in enumerate(TORCHVISION_BLOCKS[depth], start=1):
        for j in range(n):
            for c in range(1, convs + 1):
                keys += [f"layer{i}.{j}.conv{c}.weight", *bn(f"layer{i}.{j}.bn{c}")]
            if j == 0 and (i > 1 or depth >= 50):  # stride 2, or 64 -> 256 channels
                keys += [f"layer{i}.0.downsample.0.weight", *bn(f"layer{i}.0.downsample.1")]
    return [*keys, "fc.weight", "fc.bias"]


def torchvision_file(path: Path, depth: int, seed: int = 0, wrap: str | None = None) -> dict[str, torch.Tensor]:
    """Write a torchvision-layout ``resnet{depth}`` ImageNet file of a seeded ResNet; return its tensors."""
    torch.manual_seed(seed)
    source = ResNet(depth, num_classes=1000)
    with torch.no_grad():  # BatchNorm statistics that differ from a fresh model's
        for name, buffer in source.named_buffers():
            if name.endswith(("running_mean", "running_var")):
                buffer.uniform_(0.5, 1.5)
    ours = source.state_dict()
    state = {key: ours[key] for key in torchvision_keys(depth)}
    torch.save({wrap: state, "epoch": 90} if wrap else state, path)
    return state


@pytest.mark.parametrize("depth", sorted(TORCHVISION_BLOCKS))
def test_resnet_keys_are_torchvisions_at_every_depth(depth: int) -> None:
    with torch.device("meta"):
        keys = [k for k in ResNet(depth, num_classes=1000).state_dict() if not k.endswith("num_batches_tracked")]
    assert sorted(keys) == sorted(torchvision_keys(depth))


@pytest.mark.parametrize(("depth", "wrap"), [(18, None), (18, "state_dict"), (50, "model")])
def test_sne_loads_torchvision_weights_into_both_encoders(tmp_path: Path, depth: int, wrap: str | None) -> None:
    path = tmp_path / f"resnet{depth}.pth"
    state = torchvision_file(path, depth, wrap=wrap)
    with torch.device("meta"):  # nothing to initialise: every encoder tensor is overwritten
        method = build_method("sne", {"depth": depth, "pretrained": str(path)}, (32, 32))
    method.to_empty(device="cpu")
    assert method.initialisation == f"ImageNet-initialised from {path}"
    method.on_epoch_start(0, 3)
    rgb, normal = method.net.encoder_rgb, method.net.encoder_normal
    for encoder in (rgb, normal):
        own = encoder.state_dict()
        for key, value in state.items():
            if not key.startswith("fc."):
                assert torch.equal(own[key], value), key
        assert all(int(v) == 0 for k, v in own.items() if k.endswith("num_batches_tracked"))
    assert rgb.conv1.weight.data_ptr() != normal.conv1.weight.data_ptr()  # two copies, as published


def test_sne_without_weights_is_from_scratch() -> None:
    assert build_method("sne", {"depth": 18}, (32, 32)).initialisation == "from scratch"


def test_sne_wrong_depth_or_foreign_file_is_a_clear_error(tmp_path: Path) -> None:
    r34 = tmp_path / "resnet34-imagenet.pth"
    with torch.device("meta"):
        source = ResNet(34, num_classes=1000)
    torch.save(source.to_empty(device="cpu").state_dict(), r34)
    method = build_method("sne", {"depth": 18, "pretrained": str(r34)}, (32, 32))
    with pytest.raises(DataError, match=r"resnet34-imagenet\.pth: expected torchvision ResNet-18 weights, "
                                        r"found ResNet-34 weights; \d+ unexpected keys \(layer1\.2\.bn1\.bias"):
        method.on_epoch_start(0, 1)
    assert not method.pretrained_loaded
    r50 = tmp_path / "resnet50.pth"
    torchvision_file(r50, 50)
    with pytest.raises(DataError, match=r"found ResNet-50 weights; \d+ unexpected keys \(layer1\.0\.bn3\.bias, .*\); "
                                        r"23 wrong shape keys \(layer1\.0\.conv1\.weight \(64, 64, 1, 1\) "
                                        r"instead of \(64, 64, 3, 3\)"):
        build_method("sne", {"depth": 18, "pretrained": str(r50)}, (32, 32)).on_epoch_start(0, 1)
    mit = tmp_path / "mit_b0.pth"
    torch.save(MixTransformer("b0").state_dict(), mit)
    with pytest.raises(DataError, match=r"mit_b0\.pth: expected torchvision ResNet-18 weights, "
                                        r"found no torchvision ResNet keys \(first keys: stages\.0"):
        build_method("sne", {"depth": 18, "pretrained": str(mit)}, (32, 32)).on_epoch_start(0, 1)


# --- MiT / SegFormer ----------------------------------------------------------------------------------

# our module (per stage, or per block) -> the public name; {i} 0-based stage, {s} 1-based, {j} block
LAYOUT_TABLES: dict[str, dict[str, object]] = {
    "nvlabs": {
        "stage": {"patch_embed.proj": "patch_embed{s}.proj", "patch_embed.norm": "patch_embed{s}.norm",
                  "norm": "norm{s}"},
        "block": "block{s}.{j}.",
        "blocks": {"norm1": "norm1", "attn.q": "attn.q", "attn.kv": "attn.kv", "attn.proj": "attn.proj",
                   "attn.sr": "attn.sr", "attn.norm": "attn.norm", "norm2": "norm2", "mlp.fc1": "mlp.fc1",
                   "mlp.dwconv": "mlp.dwconv.dwconv", "mlp.fc2": "mlp.fc2"},
    },
    "huggingface": {
        "stage": {"patch_embed.proj": "segformer.encoder.patch_embeddings.{i}.proj",
                  "patch_embed.norm": "segformer.encoder.patch_embeddings.{i}.layer_norm",
                  "norm": "segformer.encoder.layer_norm.{i}"},
        "block": "segformer.encoder.block.{i}.{j}.",
        "blocks": {"norm1": "layer_norm_1", "attn.q": "attention.self.query",
                   "attn.kv": ("attention.self.key", "attention.self.value"), "attn.proj": "attention.output.dense",
                   "attn.sr": "attention.self.sr", "attn.norm": "attention.self.layer_norm", "norm2": "layer_norm_2",
                   "mlp.fc1": "mlp.dense1", "mlp.dwconv": "mlp.dwconv.dwconv", "mlp.fc2": "mlp.dense2"},
    },
    "mmseg": {
        "stage": {"patch_embed.proj": "backbone.layers.{i}.0.projection",
                  "patch_embed.norm": "backbone.layers.{i}.0.norm", "norm": "backbone.layers.{i}.2"},
        "block": "backbone.layers.{i}.1.{j}.",
        "blocks": {"norm1": "norm1", "attn.q": "attn.attn.in_proj_", "attn.kv": None, "attn.proj": "attn.attn.out_proj",
                   "attn.sr": "attn.sr", "attn.norm": "attn.norm", "norm2": "norm2", "mlp.fc1": "ffn.layers.0",
                   "mlp.dwconv": "ffn.layers.1", "mlp.fc2": "ffn.layers.4"},
    },
}

# the heads each public file carries besides the encoder (ignored by the loader)
HEADS = {"nvlabs": {"head.weight": (1000, 256), "head.bias": (1000,)},
         "huggingface": {"classifier.weight": (1000, 256), "classifier.bias": (1000,)},
         "mmseg": {"decode_head.conv_seg.weight": (150, 256, 1, 1),
                   "decode_head.linear_fuse.conv.weight": (256, 1024, 1, 1)}}


def public_state(source: MixTransformer, layout: str) -> dict[str, torch.Tensor]:
    """``source``'s tensors under the public names of ``layout`` (plus that file's head tensors)."""
    table = LAYOUT_TABLES[layout]
    ours = source.state_dict()
    out: dict[str, torch.Tensor] = {}
    for key, value in ours.items():
        m = re.fullmatch(r"stages\.(\d)\.(?:blocks\.(\d+)\.)?(.+)\.(weight|bias)", key)
        assert m is not None, key
        i, j, module, param = int(m[1]), m[2], m[3], m[4]
        if j is None:
            out[table["stage"][module].format(i=i, s=i + 1) + f".{param}"] = value
            continue
        prefix = table["block"].format(i=i, s=i + 1, j=j)
        name = table["blocks"][module]
        if isinstance(name, tuple):  # HF: separate key / value linears
            key_part, value_part = value.chunk(2)
            out[f"{prefix}{name[0]}.{param}"], out[f"{prefix}{name[1]}.{param}"] = key_part, value_part
        elif name == "attn.attn.in_proj_":  # mmseg: nn.MultiheadAttention's packed q, k, v
            out[f"{prefix}{name}{param}"] = torch.cat([value, ours[key.replace(".attn.q.", ".attn.kv.")]])
        elif name is not None:
            if name in ("ffn.layers.0", "ffn.layers.4") and param == "weight":  # mmseg: 1x1 convolutions
                value = value[:, :, None, None]
            out[f"{prefix}{name}.{param}"] = value
    for key, shape in HEADS[layout].items():
        out[key] = torch.randn(shape)
    return out


def seeded_mit(variant: str = "b0", seed: int = 0) -> MixTransformer:
    """A MiT whose every tensor is distinct from a fresh model's (LayerNorms and biases included)."""
    torch.manual_seed(seed)
    model = MixTransformer(variant)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.1)
    return model


@pytest.mark.parametrize(("layout", "wrap"), [("nvlabs", None), ("nvlabs", "state_dict"), ("huggingface", None),
                                              ("mmseg", "state_dict")])
def test_off_loads_each_public_mit_layout(tmp_path: Path, layout: str, wrap: str | None) -> None:
    source = seeded_mit()
    state = public_state(source, layout)
    if layout == "nvlabs" and wrap:  # an mmseg 0.x SegFormer checkpoint: backbone. prefix, decode head
        state = {f"backbone.{k}" if not k.startswith("head.") else f"decode_{k}": v for k, v in state.items()}
    path = tmp_path / f"{layout}.pth"
    torch.save({wrap: state, "meta": {"epoch": 1}} if wrap else state, path)
    method = build_method("off", {"variant": "b0", "pretrained": str(path)}, (32, 32))
    head_before = {k: v.clone() for k, v in method.net.head.state_dict().items()}
    gate_before = method.net.gate.weight.clone()
    assert method.initialisation == f"ImageNet-initialised from {path}"
    method.on_epoch_start(1, 3)  # a resumed run keeps its own weights
    assert not torch.equal(method.net.encoder.stages[0].patch_embed.proj.weight,
                           source.stages[0].patch_embed.proj.weight)
    method.on_epoch_start(0, 3)
    assert method.pretrained_loaded
    loaded = method.net.encoder.state_dict()
    expected = source.state_dict()
    assert loaded.keys() == expected.keys()
    for key, value in expected.items():
        assert torch.equal(loaded[key], value), key
    assert all(torch.equal(v, head_before[k]) for k, v in method.net.head.state_dict().items())
    assert torch.equal(method.net.gate.weight, gate_before)


def test_off_without_weights_is_from_scratch() -> None:
    assert build_method("off", {"variant": "b0"}, (32, 32)).initialisation == "from scratch"


def test_mit_wrong_variant_or_foreign_file_is_a_clear_error(tmp_path: Path) -> None:
    with torch.device("meta"):
        b1 = MixTransformer("b1")
    path = tmp_path / "mit_b1.pth"
    torch.save(public_state(b1.to_empty(device="cpu"), "nvlabs"), path)
    with pytest.raises(DataError, match=r"mit_b1\.pth: expected MiT-b0 ImageNet encoder weights, found NVlabs "
                                        r"SegFormer \(mit_b\*\.pth\) weights of MiT-b1 \(dims 64/128/320/512, "
                                        r"depths 2/2/2/2\); \d+ wrong shape keys \(stages\.0\.blocks\.0\.attn"):
        load_mit_weights(MixTransformer("b0"), path)
    state = public_state(seeded_mit(), "huggingface")
    del state["segformer.encoder.block.1.0.attention.self.value.weight"]
    state["segformer.encoder.block.0.0.mlp.dense1.weight"] = torch.zeros(3, 3)
    broken = tmp_path / "broken.bin"
    torch.save(state, broken)
    with pytest.raises(DataError, match=r"broken\.bin: .*HuggingFace.*MiT-b0.*1 missing keys "
                                        r"\(stages\.1\.blocks\.0\.attn\.kv\.weight\); 1 unexpected keys "
                                        r"\(stages\.1\.blocks\.0\.attn\.k\.weight\); 1 wrong shape keys "
                                        r"\(stages\.0\.blocks\.0\.mlp\.fc1\.weight \(3, 3\) instead of \(128, 32\)\)"):
        load_mit_weights(MixTransformer("b0"), broken)
    resnet = tmp_path / "resnet18.pth"
    with torch.device("meta"):
        r18 = ResNet(18)
    torch.save(r18.to_empty(device="cpu").state_dict(), resnet)
    with pytest.raises(DataError, match=r"resnet18\.pth: expected MiT-b0 ImageNet encoder weights in one of the "
                                        r"layouts: .*found none of them \(first keys: conv1\.weight"):
        build_method("off", {"variant": "b0", "pretrained": str(resnet)}, (32, 32)).on_epoch_start(0, 1)
    with pytest.raises(DataError, match=r"absent\.pth: expected a local file of MiT-b0.*no such file"):
        load_mit_weights(MixTransformer("b0"), tmp_path / "absent.pth")
