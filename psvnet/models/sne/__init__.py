"""SNE-RoadSeg's networks: the two-stream ResNet encoder and densely connected skip decoder."""
