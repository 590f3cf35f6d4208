"""The EPMF networks, losses, data and training in PyTorch: training and export only, never imported by
the node, the evaluator or the fusion pipeline."""
