"""Light effects of the simulator, one module each; each runs only if its scene names it."""
