"""3DFacePolicy in PyTorch: the model config, the networks (each module takes explicit sizes), the
weight rounding its export relies on, and checkpoints."""
