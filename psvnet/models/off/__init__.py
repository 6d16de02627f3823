"""OFF-Net's networks: the Mix Transformer encoder and its cross-attention fusion decoder."""
