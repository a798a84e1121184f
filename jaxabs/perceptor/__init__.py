"""Perceptor gradients (thesis ch. 4): train a perceptor through a black-box program.

Import as `from jaxabs import perceptor as pc`.
"""

from jaxabs._host_program import HostProgram as HostProgram
from jaxabs._host_program import host_program as host_program

__all__ = ["HostProgram", "host_program"]
