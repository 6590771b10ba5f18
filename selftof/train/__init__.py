"""Self-supervised training of SelfToF / SelfToF*: the loop, checkpoints, scale-out."""
