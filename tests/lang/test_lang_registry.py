"""The primitive registry: discovery, specs, errors, entry points."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from cpmlang import registry as registry_module
from cpmlang.registry import PrimitiveSpec, Registry, RegistryError, UnknownPrimitiveError, load_spec

from .conftest import PRIMITIVES, REPO

PAPER_RELATIONS = ["align", "contain", "facing_up", "place", "tilt", "touch"]
ANALYTIC_RELATIONS = ["above", "clear", "level", "upright"]
SHIPPED_RELATIONS = sorted(PAPER_RELATIONS + ANALYTIC_RELATIONS)

GOOD = """\
name: {name}
description: A relation.
signature: [function, anchor]
model:
  config: small
  hidden_dim: 16
"""


def make(root: Path, name: str, text: str | None = None) -> Path:
    folder = root / name
    folder.mkdir(parents=True)
    (folder / "spec.yaml").write_text(GOOD.format(name=name) if text is None else text)
    return folder


def test_the_six_paper_relations_are_registered(registry):
    assert registry.names() == SHIPPED_RELATIONS
    assert [n for n in registry.names() if not registry.get(n).is_analytic] == PAPER_RELATIONS
    for spec in registry:
        assert spec.description and "\n" not in spec.description
        assert spec.directory == PRIMITIVES / spec.name
        if spec.is_analytic:
            assert spec.energy.startswith("cpmlang.compose.energies:") and spec.phases and spec.is_trained
        else:
            assert spec.signature == ("function", "anchor")
            assert spec.model_config.get("config") == "small"


def test_analytic_spec_errors_name_the_key(tmp_path):
    folder = tmp_path / "near"
    folder.mkdir()
    base = "name: near\nkind: analytic\ndescription: x\nsignature: [function, static]\nenergy: m:f\n"
    cases = {
        "": None,
        "options: {margin: 0.01}\n": None,
        "options: {gap: 0.01}\n": "key 'options': unknown option 'gap'",
        "options: {margin: -1}\n": "expected a default number >= 0",
        "phases: [midway]\n": "key 'phases'",
    }
    for extra, message in cases.items():
        (folder / "spec.yaml").write_text(base + extra)
        if message is None:
            spec = registry_module.load_spec(folder)
            assert spec.is_analytic and spec.is_trained and spec.default_phase in ("start", "path")
        else:
            with pytest.raises(registry_module.RegistryError, match=message):
                registry_module.load_spec(folder)
    (folder / "spec.yaml").write_text(base.replace("energy: m:f", "energy: not an entry"))
    with pytest.raises(registry_module.RegistryError, match="key 'energy'"):
        registry_module.load_spec(folder)
    (folder / "spec.yaml").write_text("name: near\ndescription: x\nsignature: [function, anchor]\noptions: {margin: 1}\n")
    with pytest.raises(registry_module.RegistryError, match="only an analytic relation has 'options'"):
        registry_module.load_spec(folder)


def test_discover_default_root_is_the_repository(monkeypatch):
    assert registry_module.default_root() == PRIMITIVES
    assert Registry.discover(entry_points=False).names() == SHIPPED_RELATIONS


def test_env_var_folders_come_first_and_shipped_last(tmp_path, monkeypatch):
    make(tmp_path / "one", "stack")
    mine = make(tmp_path / "two", "align")
    make(tmp_path / "two", "stack")
    monkeypatch.setenv("CPMLANG_PRIMITIVES", f"{tmp_path / 'one'}{os.pathsep}{tmp_path / 'two'}")
    reg = Registry.discover(entry_points=False)
    assert reg.names() == sorted({*SHIPPED_RELATIONS, "stack"})
    assert reg.get("stack").directory == tmp_path / "one" / "stack"  # first match wins
    assert reg.get("align").directory == mine and reg.get("align").origin == "$CPMLANG_PRIMITIVES"
    assert reg.get("tilt").origin == "shipped" and reg.get("tilt").is_shipped
    assert {(s.name, s.origin) for s in reg.shadowed} == {("stack", "$CPMLANG_PRIMITIVES"), ("align", "shipped")}
    monkeypatch.setenv("CPMLANG_PRIMITIVES", str(tmp_path / "nope"))
    with pytest.raises(RegistryError, match="CPMLANG_PRIMITIVES"):
        Registry.discover(entry_points=False)


def test_user_folder_shadows_the_shipped_primitive(tmp_path, monkeypatch):
    monkeypatch.delenv("CPMLANG_PRIMITIVES", raising=False)
    monkeypatch.setenv("CPMLANG_HOME", str(tmp_path))
    mine = make(tmp_path / "primitives", "align")
    reg = Registry.discover(entry_points=False)
    assert reg.get("align").directory == mine and reg.get("align").origin == "user"
    assert not reg.get("align").is_shipped
    assert [s.origin for s in reg.shadowed] == ["shipped"]


def test_get_suggests(registry):
    assert registry.get("align").name == "align"
    with pytest.raises(UnknownPrimitiveError, match="did you mean 'align'"):
        registry.get("allign")
    with pytest.raises(UnknownPrimitiveError, match="known primitives: above, align, clear, contain"):
        registry.get("zzz")
    assert "align" in registry and "zzz" not in registry and len(registry) == len(SHIPPED_RELATIONS)


def test_trained_means_weights_exist(tmp_path):
    folder = make(tmp_path, "stack")
    spec = load_spec(folder)
    assert not spec.is_trained and spec.weights_path == folder / "model.safetensors"
    spec.weights_path.write_bytes(b"")
    assert spec.is_trained
    assert spec.to_dict()["trained"] is True
    assert spec.model_config == {"config": "small", "hidden_dim": 16}


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("description: x\nsignature: [function, anchor]\n", "missing key 'name'"),
        ("name: stack\nsignature: [function, anchor]\n", "missing key 'description'"),
        ("name: stack\ndescription: x\n", "missing key 'signature'"),
        (
            "name: stack\ndescripton: x\ndescription: x\nsignature: [function, anchor]\n",
            "unknown key 'descripton'; did you mean 'description'",
        ),
        ("name: stack\ndescription: x\nsignature: [function, function]\n", "spec.yaml:3:1: key 'signature'"),
        ("name: stack\ndescription: x\nsignature: [function]\n", "key 'signature'"),
        ("name: other\ndescription: x\nsignature: [function, anchor]\n", "differs from the folder's name 'stack'"),
        ("name: stack\ndescription: ''\nsignature: [function, anchor]\n", "key 'description'"),
        ("name: stack\ndescription: x\nsignature: [function, anchor]\nmodel: [1]\n", "key 'model'"),
        ("name: stack\ndescription: x\nsignature: [function, anchor]\nmodel: {config: 3}\n", "key 'model'"),
        ("name: stack\ndescription: x\n  signature: [oops\n", "not valid YAML"),
        ("- just\n- a list\n", "expected a mapping"),
        ("name: Stack!\ndescription: x\nsignature: [function, anchor]\n", "key 'name'"),
    ],
)
def test_bad_spec_names_file_and_key(tmp_path, monkeypatch, text, fragment):
    monkeypatch.chdir(tmp_path)
    make(tmp_path, "stack", text)
    with pytest.raises(RegistryError) as caught:
        Registry.discover(tmp_path, entry_points=False)
    rendered = caught.value.render()
    assert "stack/spec.yaml" in rendered
    assert fragment in rendered


def test_keyword_cannot_name_a_primitive(tmp_path):
    make(tmp_path, "weight")
    with pytest.raises(RegistryError, match="keyword"):
        Registry.discover(tmp_path, entry_points=False)


def test_spec_yml_is_pointed_out(tmp_path):
    (tmp_path / "stack").mkdir()
    (tmp_path / "stack" / "spec.yml").write_text(GOOD.format(name="stack"))
    with pytest.raises(RegistryError, match="spec.yml"):
        Registry.discover(tmp_path, entry_points=False)


def test_non_utf8_spec(tmp_path):
    folder = make(tmp_path, "stack")
    (folder / "spec.yaml").write_bytes(b"name: st\xffack\n")
    with pytest.raises(RegistryError, match="not valid UTF-8"):
        load_spec(folder)


def test_missing_root(tmp_path):
    with pytest.raises(RegistryError, match="no such folder"):
        Registry.discover(tmp_path / "absent", entry_points=False)


def test_duplicate_names_are_refused(tmp_path):
    spec = load_spec(make(tmp_path, "stack"))
    with pytest.raises(RegistryError, match="defined twice"):
        Registry([spec, spec])


def _fake_entry_points(monkeypatch, *targets):
    entries = [SimpleNamespace(name=f"ep{i}", value=f"pkg:obj{i}", load=(lambda t=t: t)) for i, t in enumerate(targets)]
    monkeypatch.setattr(
        registry_module.metadata,
        "entry_points",
        lambda group: entries if group == "cpmlang.primitives" else [],
    )


def test_entry_point_to_a_primitive_folder(tmp_path, monkeypatch):
    plugin = make(tmp_path / "plugin", "stack")
    _fake_entry_points(monkeypatch, str(plugin))
    reg = Registry.discover(PRIMITIVES)
    assert "stack" in reg and "align" in reg


def test_entry_point_to_a_folder_of_primitives_and_a_callable(tmp_path, monkeypatch):
    make(tmp_path / "many", "stack")
    make(tmp_path / "many", "hang")
    single = make(tmp_path / "one", "insert")
    _fake_entry_points(monkeypatch, tmp_path / "many", lambda: [single])
    reg = Registry.discover(PRIMITIVES)
    assert {"stack", "hang", "insert"} <= set(reg.names())


def test_entry_point_failures_are_cpm_errors(tmp_path, monkeypatch):
    def broken():
        raise ImportError("no module named plugin_dep")

    _fake_entry_points(monkeypatch, broken)
    with pytest.raises(RegistryError, match="failed to load: ImportError"):
        Registry.discover(PRIMITIVES)
    _fake_entry_points(monkeypatch, str(tmp_path / "nowhere"))
    with pytest.raises(RegistryError, match="does not exist"):
        Registry.discover(PRIMITIVES)
    _fake_entry_points(monkeypatch, 42)
    with pytest.raises(RegistryError, match="expected a folder path"):
        Registry.discover(PRIMITIVES)


def test_entry_point_shadows_a_shipped_primitive(tmp_path, monkeypatch):
    monkeypatch.delenv("CPMLANG_PRIMITIVES", raising=False)
    plugin = make(tmp_path, "align")
    _fake_entry_points(monkeypatch, plugin)
    reg = Registry.discover()
    assert reg.get("align").directory == plugin and reg.get("align").origin == "entry point ep0"
    assert [s.origin for s in reg.shadowed] == ["shipped"]
    assert Registry.discover(PRIMITIVES).get("align").origin == "root"  # an explicit root comes first


def test_describe_signature():
    spec = PrimitiveSpec("hang", "x", ("anchor", "function"), {}, Path("."))
    assert spec.describe_signature("F", "A") == "hang(part of A, part of F)"


def test_checking_needs_no_torch():
    code = (
        "import sys\n"
        "from cpmlang.lang import load_skill\n"
        "from cpmlang.registry import Registry\n"
        f"g = load_skill({str(REPO / 'skills' / 'pour.cpm')!r}, Registry.discover())\n"
        "assert g.skill == 'pour'\n"
        "heavy = [m for m in ('torch', 'pybullet', 'lightning', 'manifold3d', 'trimesh') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)
