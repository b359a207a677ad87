"""The modules' old names (before the folders of issue 19) import for one release, with a
``DeprecationWarning`` that names the new place (formcli/_moved.py)."""

from __future__ import annotations

import importlib
import sys

import pytest

from formcli import _moved


def _import_old(name: str):
    sys.modules.pop(name, None)  # an earlier test may have imported it (then no warning)
    with pytest.warns(DeprecationWarning, match=r"moved to formcli\."):
        return importlib.import_module(name)


def test_an_old_name_gives_the_new_module_itself():
    from formcli.log import reader
    from formcli.loop import closed_loop

    assert _import_old("formcli.closed_loop") is closed_loop
    assert _import_old("formcli.log_reader") is reader
    assert _import_old("formcli.log_reader").read_log is reader.read_log


@pytest.mark.parametrize("old", sorted(_moved.MOVED))
def test_every_old_name_imports(old):
    module = _import_old(f"formcli.{old}")
    assert module.__name__ == f"formcli.{_moved.MOVED[old]}"


def test_a_folded_module_gives_the_module_that_holds_its_names():
    assert _import_old("formcli.wording").counted(2, "step") == "2 steps"
    assert _import_old("formcli.angles").wrap(0.0) == 0.0
    assert _import_old("formcli.sweep.layout").RESULTS == "results.parquet"


def test_a_submodule_of_a_moved_package_follows_it():
    from formcli.log.encoders import scene

    assert _import_old("formcli.log_encoders.scene") is scene


def test_a_name_that_never_existed_is_still_not_found():
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("formcli.no_such_module")
    assert _moved.new_name("formcli.loop.closed_loop") is None


def test_the_old_modules_that_are_packages_now_forward_their_names():
    from formcli.cli.main import app
    from formcli.compare.comparison import compare

    with pytest.warns(DeprecationWarning, match=r"formcli\.cli\.app moved to formcli\.cli\.main"):
        from formcli.cli import app as old_app
    with pytest.warns(DeprecationWarning, match=r"moved to formcli\.compare\.comparison"):
        from formcli.compare import compare as old_compare
    assert old_app is app and old_compare is compare
    with pytest.raises(ImportError):
        from formcli.cli import no_such_name  # noqa: F401
