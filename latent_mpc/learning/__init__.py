"""Learning layer: TorchRL SAC on top of ``sim`` and ``control`` (the only layer that imports torch)."""
