"""Training: the typed settings (TrainConfig), training examples cut with the contract's windows, and
the training loop."""
