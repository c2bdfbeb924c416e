"""Entry points of the simulated bench: ``turncal sim``, ``turncal demo``, a simulated lot."""
