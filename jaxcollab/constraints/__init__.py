"""The constraints of Sec. III, one module each, and their merge (Eq. 22)."""

from jaxcollab.constraints import angular, distance, manipulability, singularity
from jaxcollab.constraints.merge import merge

__all__ = ["angular", "distance", "manipulability", "merge", "singularity"]
