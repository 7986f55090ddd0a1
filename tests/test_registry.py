"""The experiment registry: names, ``module:ATTR`` and ``file.py:ATTR`` references, entry
points, ``register``, ``canonical``; nothing imported or built before it is asked for."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import textwrap

import pytest

import rfpt_jax
from rfpt_jax import cli
from rfpt_jax.experiments import (
    BUILTIN_NAMES,
    ENTRY_POINT_GROUP,
    ExperimentError,
    canonical,
    get,
    names,
    register,
    registry,
)

ARM = textwrap.dedent(
    """
    import rfpt_jax as rj
    from rfpt_jax.experiments import ch6_duffing as ch6

    EXPERIMENT = rj.Experiment(
        name="{name}",
        plant=ch6.PLANT,
        params=ch6.PARAMS,
        settings=ch6.SETTINGS,
        controllers={{"C3": ch6.CONTROLLERS["C3"]}},
        error_fn=ch6.error_fn,
        error_names=("e1", "e2"),
    )
    NOT_AN_EXPERIMENT = 3

    def make():
        return EXPERIMENT
    """
)


@pytest.fixture
def isolated(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTERED", {})  # registrations end with the test


def test_builtin_names_resolve_to_their_experiments():
    assert names()[: len(BUILTIN_NAMES)] == list(BUILTIN_NAMES)
    for name in ("ch6-duffing", "ch5-fhn-noise", "ch12-abs"):
        assert get(name).name == name
    assert get("ch6-duffing") is get("rfpt_jax.experiments.ch6_duffing:EXPERIMENT")


def test_file_reference_relative_to_a_directory(tmp_path, monkeypatch):
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "my_exp.py").write_text(ARM.format(name="file-exp"))
    exp = get("my_exp.py:EXPERIMENT", relative_to=tmp_path / "cfg")
    assert exp.name == "file-exp" and exp.rfpt_key("C3") is None
    assert get("my_exp.py:make", relative_to=tmp_path / "cfg") is exp  # a factory, same module
    monkeypatch.chdir(tmp_path)
    assert get("cfg/my_exp.py:EXPERIMENT") is exp  # relative to the current directory
    ref = canonical("cfg/my_exp.py:EXPERIMENT")
    assert ref == f"{tmp_path / 'cfg' / 'my_exp.py'}:EXPERIMENT"
    assert get(ref) is exp


@pytest.mark.parametrize(
    ("ref", "says"),
    [
        ("no-such-experiment", "unknown experiment 'no-such-experiment'; known: plants-gallery"),
        ("missing.py:EXPERIMENT", "no file"),
        ("no_such_module_xyz:EXPERIMENT", "No module named 'no_such_module_xyz'"),
        ("rfpt_jax.experiments.ch6_duffing:NOPE", "has no 'NOPE'"),
        ("rfpt_jax.experiments.ch6_duffing:PARAMS", "got a dict, not an rfpt_jax.Experiment"),
        ("rfpt_jax.experiments.ch6_duffing:", "expected 'package.module:ATTR'"),
    ],
)
def test_bad_references_are_one_line(ref, says):
    with pytest.raises(ExperimentError) as e:
        get(ref)
    assert says in str(e.value) and "\n" not in str(e.value)


def test_a_failing_user_file_is_one_line(tmp_path):
    (tmp_path / "broken.py").write_text("import jax\nraise RuntimeError('payload unknown')\n")
    with pytest.raises(ExperimentError, match="RuntimeError: payload unknown"):
        get("broken.py:EXPERIMENT", relative_to=tmp_path)


def test_register_object_and_reference(isolated, tmp_path):
    exp = dataclasses.replace(get("ch6-duffing"), name="my-duffing")
    assert register(exp) == "my-duffing"
    assert get("my-duffing") is exp and "my-duffing" in names()
    with pytest.raises(ExperimentError, match="already registered"):
        register(exp)
    with pytest.raises(ExperimentError, match="already registered"):
        register(exp, "ch6-duffing")
    with pytest.raises(ExperimentError, match="registered in this process only"):
        canonical("my-duffing")  # a Dask worker could not find it
    (tmp_path / "e.py").write_text(ARM.format(name="by-ref"))
    register(f"{tmp_path / 'e.py'}:EXPERIMENT", "by-ref")
    assert canonical("by-ref") == "by-ref" and get("by-ref").name == "by-ref"
    assert rfpt_jax.register is register and rfpt_jax.get is get


def test_entry_point_group_and_rfpt_list(tmp_path, monkeypatch, capsys):
    dist = tmp_path / "arm_pkg-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: arm-pkg\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\narm-from-pkg = arm_pkg_mod:EXPERIMENT\n"
    )
    (tmp_path / "arm_pkg_mod.py").write_text(ARM.format(name="arm-from-pkg"))
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "arm-from-pkg" in names()
    assert get("arm-from-pkg").name == "arm-from-pkg"
    assert cli.main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == names()
    assert lines[-1].startswith("arm-from-pkg")


def test_nothing_is_imported_or_built_at_import_time():
    code = (
        "import sys, rfpt_jax, rfpt_jax.experiments; "
        "mods = [m for m in sys.modules if m.startswith('rfpt_jax.experiments.ch')]; "
        "assert not mods, mods; print('ok')"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
