"""The top-level API: ``import jaxwalk as jw`` gives every name of ``__all__``, loaded on first use."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import jaxwalk as jw

REPO_ROOT = Path(__file__).resolve().parent.parent
SUBPROCESS_TIMEOUT_S = 120


@pytest.mark.parametrize("name", jw.__all__)
def test_every_public_name_resolves(name):
    assert getattr(jw, name) is not None
    assert name in dir(jw)


def test_the_api_names_are_the_modules_objects():
    from jaxwalk import gait, periodic, presets, simulate, sweep

    assert jw.default_params is presets.default_params
    assert jw.solve_gait is periodic.solve and jw.periodic_gait is periodic.periodic_gait
    assert jw.step_descriptors is gait.step_descriptors and jw.run_sweep is sweep.run_sweep
    # the package keeps the function even though the submodule jaxwalk.simulate is imported
    assert jw.simulate is sys.modules["jaxwalk.simulate"].simulate and callable(simulate)
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        jw.no_such_name  # noqa: B018


def test_docs_api_lists_every_name():
    text = (REPO_ROOT / "docs" / "api.md").read_text()
    missing = [n for n in jw.__all__ if n != "__version__" and f"`{n}" not in text]
    assert not missing, missing


_CHEAP = textwrap.dedent(
    """
    import sys
    import jaxwalk as jw
    loaded = sorted(m for m in sys.modules if m.startswith(("jaxwalk.", "optimize", "matplotlib")))
    assert loaded == ["jaxwalk._xla"], loaded
    import jaxwalk.sweep  # imports the module jaxwalk.simulate, which must not replace the function
    assert jw.simulate.__name__ == "simulate" and jw.simulate.__module__ == "jaxwalk.simulate"
    print("ok")
    """
)


def test_import_jaxwalk_is_cheap_and_lazy():
    run = subprocess.run(
        [sys.executable, "-c", _CHEAP],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=SUBPROCESS_TIMEOUT_S,
    )
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr[-2000:]
