"""latent-mpc: learning the references of online MPC for urban self-driving, on SUMO.

Importing the package imports nothing else, so that ``latent_mpc.deploy`` runs without the platform's
stack; ``latent_mpc.sim`` registers the gymnasium environments (``gymnasium.make("latent_mpc/RingRoad-v0")``
after ``import latent_mpc.sim``, or ``gymnasium.make("latent_mpc.sim:latent_mpc/RingRoad-v0")``).
"""

__version__ = "0.3.0"
