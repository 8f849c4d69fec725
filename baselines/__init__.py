"""What differs per baseline method; everything else is the shared harness (``latent_mpc.harness``)."""
