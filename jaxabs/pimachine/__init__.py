"""The pi-machine (thesis ch. 5): program induction from observation traces.

Import as `from jaxabs import pimachine as pm`.
"""

__all__: list[str] = []
