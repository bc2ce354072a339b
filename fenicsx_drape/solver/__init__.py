"""The time loop: explicit central differences over the force terms, the stable step, the
energy balance, the history and the health checks."""
