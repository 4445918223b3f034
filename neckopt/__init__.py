"""neckopt: design tool for cable-driven parallel necks with a compression-spring spine.

Model and conventions: Gao, Xu, Zhao & Xi (2012), Advanced Robotics 26; see README.md.
"""

_API = ("ConfigError", "InputError", "Mechanism", "Solution", "Solutions", "describe", "load_config",
        "solve", "solve_poses", "solve_forward", "solve_trajectory", "ForwardResult")


def __getattr__(name: str):
    # The API (and CasADi behind it) loads on first use, so that `import neckopt` and the command
    # line start fast and a Ctrl-C while CasADi loads reaches main()'s handler.
    if name in _API:
        from . import api
        return getattr(api, name)
    if name == "clear_caches":
        from .cache import clear_caches
        return clear_caches
    if name == "__version__":
        return _version()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _version() -> str:
    from importlib import metadata
    try:
        return metadata.version("neckopt")
    except metadata.PackageNotFoundError:     # run from a source tree that is not installed
        return "0.1.0"


__all__ = [*_API, "clear_caches", "__version__"]
