"""The simulation step: scenario -> diagram -> engine -> runner."""
