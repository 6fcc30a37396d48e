"""The floor of the house: errors, settings, the plug-in registry, memory budget, deferred numba."""
