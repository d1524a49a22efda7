"""What exists in the world: the runway specs, their painted markings and lights, the conditions d."""
