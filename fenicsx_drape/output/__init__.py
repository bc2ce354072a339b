"""What a run writes: XDMF frames, results.json, checkpoints."""
