"""Training SelfToF / SelfToF*, self-supervised or supervised: the loop, checkpoints, scale-out."""
