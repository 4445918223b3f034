import math
from pathlib import Path

import pytest

from neckopt import load_config

ROOT = Path(__file__).resolve().parents[1]
PROTOTYPE = ROOT / "configs" / "gao2012.yaml"


def near_critical(mech, excess):
    """mech with its rigidity `excess` (relative) above the one that buckles it at t0."""
    import dataclasses
    from neckopt import spring
    critical = spring.buckling_parameter(mech.spring, mech.t0) ** 2 * mech.spring.beta0 / (4 * math.pi ** 2)
    return mech.replace(spring=dataclasses.replace(mech.spring, flexural_rigidity=critical * (1 + excess)))


def run(capsys, *argv):
    """main(argv) as the command line runs it: (exit code, stdout, stderr)."""
    from neckopt.cli import main
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Compiled code goes to a cache of this test session's own, not the user's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("NECKOPT_CACHE", str(tmp_path_factory.mktemp("neckopt_cache")))
        yield


@pytest.fixture(scope="session")
def mech():
    return load_config(PROTOTYPE)


@pytest.fixture
def write_config(tmp_path):
    """Write a variant of the prototype YAML with some text replaced; returns its path."""
    def write(old: str | None = None, new: str = "", name: str = "variant.yaml", append: str = ""):
        text = PROTOTYPE.read_text()
        if old is not None:
            assert old in text, old
            text = text.replace(old, new)
        path = tmp_path / name
        path.write_text(text + append)
        return path
    return write


DEG = math.pi / 180
