"""The time loop: explicit central differences, the stable step, health checks."""
