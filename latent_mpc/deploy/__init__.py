"""Deployment: an exported controller run with numpy, onnxruntime and casadi alone.

``from latent_mpc.deploy import Controller``; ``c = Controller.load(DIR)``; ``c.reset()``;
``a, delta = c.act(obs)`` and ``c.status``. Exports are written by ``python -m latent_mpc export``
(``latent_mpc.deploy.export``, which needs the platform). Never imports torch, TorchRL, gymnasium
or libsumo (a test checks it in a process where importing them fails).
"""

from latent_mpc.deploy.runtime import Controller, ExportError, ObservationError, StepStatus

__all__ = ["Controller", "ExportError", "ObservationError", "StepStatus"]
