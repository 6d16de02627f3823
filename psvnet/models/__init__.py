"""Network building blocks: PSV-Net's U-Net (Net-I), VGG-16 image feature extractor and GCN (Net-II),
and the baselines' backbones (ResNet, Mix Transformer)."""
