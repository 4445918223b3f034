"""neckopt: design tool for cable-driven parallel necks with a compression-spring spine.

Model and conventions: Gao, Xu, Zhao & Xi (2012), Advanced Robotics 26; see README.md.
"""
from .api import (ConfigError, InputError, Mechanism, Solution, Solutions, describe, load_config,
                  solve, solve_poses)

__version__ = "0.1.0"
__all__ = ["ConfigError", "InputError", "Mechanism", "Solution", "Solutions", "describe",
           "load_config", "solve", "solve_poses", "__version__"]
