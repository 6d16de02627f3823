"""OFF-Net (Min et al., ICRA 2022): a Mix-Transformer RGB + surface-normal network for free space.

- Stage 1 of a SegFormer Mix Transformer (:mod:`psvnet.models.off.mit`) is shared: RGB and normals go
  through the same weights (in one batched call).
- Gate (per token): ``a = sigmoid(Linear(rgb + normal))`` with one scalar per token (Linear C1 -> 1,
  **decision**: a per-token, not per-channel, weight, as the spec's "per-token gate" reads), and the
  fused tokens ``(1 + a) * rgb + (2 - a) * normal`` continue through stages 2-4.
- SegFormer all-MLP head: per stage a Linear to ``embed_dim`` (256) channels, upsampled bilinearly to
  1/4 resolution, concatenated (stage 4 first, as SegFormer), 1x1 conv + BN + ReLU fuse, dropout 0.1,
  1x1 classifier. The stage-1 input to the head is the fused (gated) map.
- Output: 2-class logits at 1/4 resolution (ceil(H/4), ceil(W/4)).
- Trained from scratch as released, or with a local ImageNet MiT file loaded into ``encoder``
  (:func:`psvnet.models.off.mit.load_mit_weights`; its stage 1 is the shared one).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from psvnet.models.off.mit import MixTransformer, init_segformer, tokens_to_map


class AllMLPHead(nn.Module):
    """SegFormer decode head: four stage maps -> (B, num_classes, H/4, W/4) logits.

    Args:
        dims: channels of the four stage maps.
        embed_dim: unified channel width (256).
        num_classes: output classes.
        dropout: dropout before the classifier (SegFormer: 0.1).
    """

    def __init__(self, dims: tuple[int, int, int, int], embed_dim: int = 256, num_classes: int = 2,
                 dropout: float = 0.1) -> None:
        super().__init__()
        self.linear_c = nn.ModuleList(nn.Linear(d, embed_dim) for d in dims)
        self.fuse = nn.Conv2d(4 * embed_dim, embed_dim, 1, bias=False)
        self.fuse_bn = nn.BatchNorm2d(embed_dim)
        self.dropout = nn.Dropout2d(dropout)
        self.linear_pred = nn.Conv2d(embed_dim, num_classes, 1)
        nn.init.kaiming_normal_(self.fuse.weight, mode="fan_out", nonlinearity="relu")
        nn.init.normal_(self.linear_pred.weight, 0.0, 0.01)
        nn.init.zeros_(self.linear_pred.bias)

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        size = feats[0].shape[-2:]
        outs = []
        for f, linear in zip(feats, self.linear_c, strict=True):
            e = tokens_to_map(linear(f.flatten(2).transpose(1, 2)), (f.shape[2], f.shape[3]))
            if e.shape[-2:] != size:
                e = F.interpolate(e, size=size, mode="bilinear", align_corners=False)
            outs.append(e)
        x = F.relu(self.fuse_bn(self.fuse(torch.cat(outs[::-1], dim=1))), inplace=True)
        return self.linear_pred(self.dropout(x))


class OFFNet(nn.Module):
    """OFF-Net: (B, 3, H, W) RGB + (B, 3, H, W) normals -> (B, num_classes, ceil(H/4), ceil(W/4)) logits.

    Args:
        variant: Mix Transformer variant (``b0``, ``b1``, ``b2``; the paper uses b2).
        num_classes: output classes (2).
        embed_dim: all-MLP head width (256).
        drop_path_rate: encoder stochastic depth (SegFormer: 0.1).
    """

    def __init__(self, variant: str = "b2", num_classes: int = 2, embed_dim: int = 256,
                 drop_path_rate: float = 0.1) -> None:
        super().__init__()
        self.encoder = MixTransformer(variant, in_chans=3, drop_path_rate=drop_path_rate)
        dims = self.encoder.spec.dims
        self.gate = nn.Linear(dims[0], 1)
        self.head = AllMLPHead(dims, embed_dim, num_classes)
        self.gate.apply(init_segformer)

    def forward(self, rgb: torch.Tensor, normals: torch.Tensor) -> torch.Tensor:
        if rgb.shape != normals.shape or rgb.ndim != 4 or rgb.shape[1] != 3:
            raise ValueError(f"OFFNet expects rgb and normals of shape (B, 3, H, W), got "
                             f"{tuple(rgb.shape)} and {tuple(normals.shape)}")
        b = rgb.shape[0]
        tokens, hw = self.encoder.stages[0].tokens(torch.cat([rgb, normals], dim=0))
        t_rgb, t_normal = tokens[:b], tokens[b:]
        a = torch.sigmoid(self.gate(t_rgb + t_normal))
        x = tokens_to_map((1.0 + a) * t_rgb + (2.0 - a) * t_normal, hw)
        feats = [x]
        for stage in self.encoder.stages[1:]:
            x = stage(x)
            feats.append(x)
        return self.head(feats)
