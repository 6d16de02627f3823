"""PSV-Net's networks: Net-I (U-Net E1 + decoder D1, :mod:`.neti`) and Net-II (VGG-16 IFE + GCN, :mod:`.netii`)."""
