"""Configuration and session files: loading (YAML safe load only), schema validation, defaults."""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

from pipeline.errors import ConfigError

SCHEMA_DIR = Path(__file__).resolve().parents[1] / "schemas"


def _safe_load(stream):
    """``yaml.safe_load`` with libyaml's parser when present (the same safe constructor, no
    Python tags, 8x faster on a 137-sweep session), refusing what a safe load accepts but a
    session or config file must not have: a key given twice in one mapping (the later one
    would win without a word) and an alias of a mapping or list (``*name``: shared objects
    that every copy and walk of the document expands, a billion-laughs file grows to
    gigabytes), and merge keys (``<<``, which copy an aliased mapping). Aliases of scalars
    stay allowed: they cannot multiply."""
    loader = _strict_loader_class()(stream)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


@functools.lru_cache(maxsize=None)
def _strict_loader_class():
    import yaml
    from yaml.constructor import ConstructorError

    base = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

    class StrictLoader(base):
        def construct_object(self, node, deep=False):
            # the composer hands an alias over as the anchored node itself: a collection
            # node met a second time is an alias of it
            if node in self.constructed_objects and not isinstance(node, yaml.ScalarNode):
                raise ConstructorError(
                    None, None, f"an alias (*name) of the {node.id} anchored at line "
                    f"{node.start_mark.line + 1}: expected no aliases of mappings or lists",
                    node.start_mark)
            return super().construct_object(node, deep=deep)

        def construct_mapping(self, node, deep=False):
            if isinstance(node, yaml.MappingNode):
                seen = {}
                for key_node, _ in node.value:
                    if key_node.tag == "tag:yaml.org,2002:merge":
                        # a merge copies the aliased mapping's pairs without constructing it:
                        # chained merges multiply like aliases do
                        raise ConstructorError(
                            None, None, f"a merge key (<<) on line {key_node.start_mark.line + 1}"
                            f": expected plain keys (merge keys are not read)",
                            key_node.start_mark)
                    if not isinstance(key_node, yaml.ScalarNode):
                        continue
                    key = self.construct_object(key_node)
                    try:
                        hash(key)
                    except TypeError:
                        continue
                    line = key_node.start_mark.line + 1
                    if key in seen:
                        raise ConstructorError(
                            None, None, f"key {key!r} on line {line} repeats the key of line "
                            f"{seen[key]}: expected each key once in a mapping",
                            key_node.start_mark)
                    seen[key] = line
            return super().construct_mapping(node, deep=deep)

    return StrictLoader


def _load_yaml(path):
    import yaml

    try:
        with open(path, encoding="utf-8") as fh:
            return _safe_load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None


@functools.lru_cache(maxsize=None)
def _schema_json(name: str) -> str:
    return json.dumps(_load_yaml(SCHEMA_DIR / f"{name}.schema.yaml"))


def schema(name: str) -> dict:
    return json.loads(_schema_json(name))


@functools.lru_cache(maxsize=None)
def _validator(name: str):
    return _defaulting_validator(schema(name))


def _defaulting_validator(schema_doc):
    """A Draft 2020-12 validator that also fills in ``default`` values (as Snakemake does)."""
    from jsonschema import Draft202012Validator, validators

    base = Draft202012Validator

    def set_defaults(validator, properties, instance, sch):
        if isinstance(instance, dict):
            for prop, sub in properties.items():
                if "default" in sub and prop not in instance:
                    instance[prop] = json.loads(json.dumps(sub["default"]))
        yield from base.VALIDATORS["properties"](validator, properties, instance, sch)

    cls = validators.extend(base, {"properties": set_defaults})
    return cls(schema_doc)


def validate(doc: dict, name: str, source: str = "<config>") -> dict:
    """Validate ``doc`` against ``schemas/<name>.schema.yaml`` in place, filling defaults."""
    if not isinstance(doc, dict):
        raise ConfigError(f"{source}: expected a mapping at the top level, found {type(doc).__name__}")
    v = _validator(name)
    errors = sorted(v.iter_errors(doc), key=lambda e: list(e.absolute_path))
    if errors:
        msgs = [f"{'/'.join(map(str, e.absolute_path)) or '<top>'}: {e.message}" for e in errors]
        raise ConfigError(f"{source}: invalid {name} file:\n  " + "\n  ".join(msgs))
    return doc


@functools.lru_cache(maxsize=None)
def _section_validator(name: str, section: str):
    return _defaulting_validator(schema(name)["properties"][section])


def section_options(section: str, doc: dict | None = None, source: str = "--options",
                    name: str = "config") -> dict:
    """One section of the config (``doc``; empty: all defaults) validated against its part of
    ``schemas/<name>.schema.yaml``, with the schema's defaults filled in (a new dict). The
    schema is the one source of the defaults: a step run by hand with a partial section gets
    the same values as the workflow, and a misspelt key is an error, not ignored."""
    filled, msgs = _checked_section(name, section, json.dumps(doc or {}, sort_keys=True))
    if msgs:
        raise ConfigError(f"{source}: invalid {name} section {section!r}:\n  "
                          + "\n  ".join(msgs))
    return json.loads(filled)


@functools.lru_cache(maxsize=256)
def _checked_section(name: str, section: str, text: str) -> tuple[str, tuple]:
    """The section as JSON with its defaults, and the validation errors, of a section given
    as JSON: cached, since a step validates the same options for every sweep (twice per
    sweep in the head correction, 15 % of its time)."""
    doc = json.loads(text)
    errors = sorted(_section_validator(name, section).iter_errors(doc),
                    key=lambda e: list(e.absolute_path))
    msgs = tuple(f"{'/'.join(map(str, [section, *e.absolute_path]))}: {e.message}"
                 for e in errors)
    return json.dumps(doc), msgs


@functools.lru_cache(maxsize=None)
def _format_defaults_json(fmt: str) -> str:
    props = schema("session").get("$defs", {}).get(f"{fmt}_options", {}).get("properties", {})
    return json.dumps({k: v["default"] for k, v in props.items() if "default" in v})


def format_defaults(fmt: str) -> dict:
    """The defaults of a reader's ``format_options``, from the session schema
    (``$defs/<fmt>_options``): one source for the session file and direct reader calls."""
    return json.loads(_format_defaults_json(fmt))


def load_config(path="config/config.yaml", overrides: dict | None = None) -> dict:
    doc = _load_yaml(path) or {}
    if overrides:
        doc.update(overrides)
    return validate(doc, "config", str(path))


def config_hash(doc) -> str:
    """SHA-256 of the canonical JSON of a config (section); recorded in outputs."""
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()
