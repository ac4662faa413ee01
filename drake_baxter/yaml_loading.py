"""A safe, bounded YAML pre-parse for every file the project reads, with file:line:column errors.

``yaml_load_typed`` (pydrake) turns a YAML document into our dataclasses, but it reports a
syntax error as a PyYAML traceback, lets the last of two equal keys win silently, accepts
any ``!tag`` and expands aliases without limit. Every document is therefore parsed here
first, once, and refused with a one-line :class:`~drake_baxter.errors.ConfigurationError`
naming the source, line and column when it:

- does not parse (a missing bracket, a tab, an undefined alias, two documents), or has a
  tag outside the YAML core schema;
- repeats a key in one mapping (``<<`` merge keys may still be overridden, as YAML intends);
- is larger than :data:`MAX_YAML_BYTES`, nests deeper than :data:`MAX_YAML_DEPTH`, or
  expands (aliases counted every time they are used) to more than :data:`MAX_YAML_NODES`
  nodes: a "billion laughs" file is refused before anything walks it.

The checked plain data (dicts, lists, scalars) is returned, so callers can check it
against their schema before handing the same text to ``yaml_load_typed``.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from drake_baxter.errors import ConfigurationError

__all__ = [
    "MAX_YAML_BYTES",
    "MAX_YAML_DEPTH",
    "MAX_YAML_NODES",
    "format_yaml_error",
    "load_yaml_text",
    "read_yaml_file",
]

#: Largest YAML text accepted [bytes]. A scenario is a few KiB; 256 KiB holds a stylus script of
#: some 6000 keyframes and still loads in a few seconds (pydrake's loader is pure Python).
MAX_YAML_BYTES = 256 * 1024
#: Most nodes a document may expand to, every alias use counted (a 256 KiB file has about 50 000).
MAX_YAML_NODES = 200_000
#: Deepest nesting of collections accepted (a scenario nests about 6 deep).
MAX_YAML_DEPTH = 32

# libyaml when PyYAML was built with it (about 10x faster); the pure-Python parser otherwise.
_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_MERGE_TAG = "tag:yaml.org,2002:merge"


def format_yaml_error(error: yaml.YAMLError, source: str) -> str:
    """``source:line:column: problem`` (1-based) for a PyYAML error, with its context if any."""
    mark = getattr(error, "problem_mark", None) or getattr(error, "context_mark", None)
    where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark is not None else source
    problem = getattr(error, "problem", None)
    if problem is None:  # a ReaderError (a byte that is not text) or a bare YAMLError
        position = getattr(error, "position", None)
        if position is None:
            return f"{source}: {error}"
        return f"{source}: byte {position}: {getattr(error, 'reason', error)}"
    context, context_mark = getattr(error, "context", None), getattr(error, "context_mark", None)
    if context and context_mark is not None and context_mark is not mark:
        context += f" that starts at line {context_mark.line + 1}, column {context_mark.column + 1}"
    return f"{where}: {problem}" + (f" ({context})" if context else "")


def _where(source: str, node) -> str:
    return f"{source}:{node.start_mark.line + 1}:{node.start_mark.column + 1}"


def _check_graph(root, source: str) -> None:
    """Refuses a composed document that repeats a key, nests too deep, or expands to too many nodes.

    Runs on the node graph before anything is constructed (so before merge keys are flattened):
    a shared (aliased) node is measured once but counted at every use, and an alias inside
    its own anchor is refused.
    """
    sizes: dict[int, int] = {}  # id(node) -> expanded size
    on_path: set[int] = set()

    def size(node, depth: int) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if depth > MAX_YAML_DEPTH:
            raise ConfigurationError(f"{_where(source, node)}: nested deeper than {MAX_YAML_DEPTH} levels")
        if key in on_path:
            raise ConfigurationError(f"{_where(source, node)}: an alias refers to a node that contains it")
        on_path.add(key)
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if isinstance(key_node, yaml.ScalarNode) and key_node.tag != _MERGE_TAG:
                    first = seen.setdefault((key_node.tag, key_node.value), key_node)
                    if first is not key_node:
                        raise ConfigurationError(
                            f"{_where(source, key_node)}: key {key_node.value!r} is given twice in one mapping "
                            f"(first at line {first.start_mark.line + 1}); give each key once"
                        )
            children = [child for pair in node.value for child in pair]
        else:
            children = node.value if isinstance(node, yaml.SequenceNode) else ()
        total = 1
        for child in children:
            total += size(child, depth + 1)
            if total > MAX_YAML_NODES:
                raise ConfigurationError(
                    f"{_where(source, root)}: the document expands to more than "
                    f"{MAX_YAML_NODES} nodes (aliases counted each time they are used)"
                )
        on_path.discard(key)
        sizes[key] = total
        return total

    size(root, 0)


def load_yaml_text(text: str, source: str = "<string>"):
    """The plain data of one YAML document in ``text``, checked as the module docstring says.

    Args:
        text: the YAML text. source: what messages call it (a file name, ``--scenario-text``).
    Returns:
        dicts, lists and scalars; None for an empty document.
    Raises:
        ConfigurationError: ``source:line:column: problem`` for every refusal.
    """
    if not isinstance(text, str):
        raise ConfigurationError(f"{source}: YAML text must be a str, got {type(text).__name__}")
    size = len(text.encode("utf-8", errors="replace"))
    if size > MAX_YAML_BYTES:
        raise ConfigurationError(
            f"{source}: {size} bytes is larger than the {MAX_YAML_BYTES} bytes a YAML file may have"
        )
    loader = _Loader(text)
    try:
        node = loader.get_single_node()  # refuses a second document
        if node is None:
            return None
        _check_graph(node, source)
        return loader.construct_document(node)
    except yaml.YAMLError as error:
        raise ConfigurationError(format_yaml_error(error, source)) from None
    except RecursionError:
        raise ConfigurationError(f"{source}: nested too deeply to parse") from None
    finally:
        loader.dispose()


def read_yaml_file(filename, what: str = "YAML file") -> str:
    """The text of a YAML file, refused before it is read if it is missing, not a file, or too large.

    Raises:
        ConfigurationError: naming ``what`` and the file.
    """
    path = Path(filename)
    try:
        if not path.is_file():
            raise ConfigurationError(
                f"{what} not found: {filename}" if not path.exists() else f"{what} {filename} is not a regular file"
            )
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise ConfigurationError(
                f"{what} {filename}: {size} bytes is larger than the {MAX_YAML_BYTES} bytes a YAML file may have"
            )
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise ConfigurationError(f"{what} {filename}: byte {error.start} is not UTF-8 text") from None
    except OSError as error:
        raise ConfigurationError(f"{what} {filename}: cannot read it: {error.strerror or error}") from None
