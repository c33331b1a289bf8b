"""Network building blocks: U-Net encoders, a Point Transformer, the memory state-space model."""
