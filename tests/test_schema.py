"""Each config key is declared once, in its schema: the YAML under conf/ pulls the schemas'
nodes in and sets a schema's key only to change its default, as an option does."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import pytest
from _conf import CONF
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from cirl_trl.config import SCHEMAS, check_config
from cirl_trl.envs.town_schema import TownSchema
from cirl_trl.errors import ConfigError
from cirl_trl.schema import defaults

YAML_FILES = sorted(p.relative_to(CONF).as_posix() for p in CONF.rglob("*.yaml"))


def _schema_nodes(path: str) -> list[tuple[str, str]]:
    """``(schema name, where in this file)`` for each ``/cirl/<name>@<package>`` it pulls in."""
    entries = OmegaConf.load(CONF / path).get("defaults") or []
    found = []
    for entry in entries:
        if isinstance(entry, str) and entry.startswith("/cirl/"):
            name, _, package = entry[len("/cirl/"):].partition("@")
            found.append((name, "" if package in ("", "_here_") else package))
    return found


def _copies(written: object, default: object, schema: type, where: str) -> list[str]:
    """The keys of ``written`` (a YAML node) that repeat ``schema``'s default."""
    if not isinstance(written, dict):
        return []
    copies = []
    for f in fields(schema):
        if f.name not in written:
            continue
        nested = f.metadata.get("schema")
        if nested is not None:
            copies += _copies(written[f.name], default[f.name], nested, f"{where}{f.name}.")
        elif written[f.name] == default[f.name]:
            copies.append(f"{where}{f.name}={written[f.name]!r}")
    return copies


def test_some_yaml_files_pull_in_the_schemas():
    pulled = {name for path in YAML_FILES for name, _ in _schema_nodes(path)}
    assert pulled == set(SCHEMAS)  # every schema's node is used, by name


@pytest.mark.parametrize("path", YAML_FILES)
def test_no_yaml_file_repeats_a_schema_default(path):
    raw = OmegaConf.to_container(OmegaConf.load(CONF / path))
    raw.pop("defaults", None)
    copies = []
    for name, package in _schema_nodes(path):
        node = OmegaConf.select(OmegaConf.create(raw), package) if package else raw
        if node is not None:
            node = OmegaConf.to_container(node) if not isinstance(node, dict) else node
            copies += _copies(node, defaults(SCHEMAS[name]), SCHEMAS[name],
                              f"{package}." if package else "")
    assert not copies, f"{path} repeats its schema's defaults: {', '.join(copies)}"


def test_a_key_taken_out_of_the_config_is_named_as_missing():
    with initialize_config_dir(str(Path(CONF)), version_base="1.3"):
        cfg = compose("train_il", overrides=["~il.augment.colour"])
    with pytest.raises(ConfigError, match=r"^il\.augment\.colour is missing$"):
        check_config(cfg, "train_il")


def test_each_call_of_defaults_gives_its_own_copy():
    first = defaults(TownSchema)
    first["camera"]["kind"] = "changed"
    first["weather"] = "changed"
    second = defaults(TownSchema)
    assert second["camera"]["kind"] != "changed" and second["weather"] != "changed"
    assert second == OmegaConf.to_container(OmegaConf.structured(TownSchema))
