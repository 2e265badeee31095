"""YAML parsed into a tree that remembers where every value came from.

PyYAML's ``SafeLoader`` composes the node tree (which carries marks); we turn
it into :class:`Node` objects holding the constructed Python value plus the
1-based line of the value, the line of the key (or sequence item) that holds
it and its dotted field path (``tasks[2].position_m``,
``gains.explicit."t1->t5"``). Duplicate keys in a mapping are an error here,
not a silent overwrite as in ``yaml.safe_load``.
"""

import re

import yaml

from ..errors import MissionError

_PLAIN_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def key_path(parent, key):
    """Dotted path of ``key`` under ``parent``; odd keys are double-quoted."""
    part = key if _PLAIN_KEY.match(key) else '"' + key.replace('"', '\\"') + '"'
    return f"{parent}.{part}" if parent else part


class Node:
    """One YAML value: ``kind`` is "map", "seq" or "scalar".

    ``value`` is ``dict[str, Node]`` (document order), ``list[Node]`` or the
    constructed scalar (int, float, bool, str, None, ...).
    """

    __slots__ = ("kind", "value", "line", "key_line", "path", "source")

    def __init__(self, kind, value, line, key_line, path, source):
        self.kind = kind
        self.value = value
        self.line = line
        self.key_line = key_line
        self.path = path
        self.source = source

    def error(self, problem, at_key=False, field=None):
        """A :class:`MissionError` at this value (or at its key).

        Scalars report their own line; collections (often block lists or
        mappings that start on the next line) the line of their key.
        """
        line = self.key_line if at_key or self.kind != "scalar" else self.line
        return MissionError(self.source, line, field or self.path or "mission", _one_line(problem))

    def child_error(self, name, problem):
        """Error about a key ``name`` missing from this mapping (at the mapping's key line)."""
        return MissionError(self.source, self.key_line, key_path(self.path, name), _one_line(problem))

    def get(self, key):
        return self.value.get(key) if self.kind == "map" else None

    def plain(self):
        """The value as plain Python (dicts, lists, scalars), like ``yaml.safe_load``."""
        if self.kind == "map":
            return {k: v.plain() for k, v in self.value.items()}
        if self.kind == "seq":
            return [v.plain() for v in self.value]
        return self.value


def _one_line(text):
    return " ".join(str(text).split())


def _line_of(text, index):
    return text.count("\n", 0, max(0, index)) + 1


def parse_file(path):
    """Read and parse the mission file at ``path`` into a :class:`Node` tree."""
    source = str(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as err:
        raise MissionError(source, 0, "file", f"cannot read: {err.strerror or err}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise MissionError(source, line, "yaml", "file is not valid UTF-8 text") from None
    return parse_text(text, source)


def parse_text(text, source):
    loader = yaml.SafeLoader(text)
    try:
        try:
            root = loader.get_single_node()
        except yaml.MarkedYAMLError as err:
            mark = err.problem_mark or err.context_mark
            line = mark.line + 1 if mark is not None else 0
            problem = err.problem or err.context or "invalid YAML"
            if err.context and err.problem:
                problem = f"{err.problem} ({err.context})"
            raise MissionError(source, line, "yaml", _one_line(problem)) from None
        except yaml.reader.ReaderError as err:
            raise MissionError(source, _line_of(text, err.position), "yaml",
                               _one_line(f"unacceptable character #x{err.character:04x}"
                                         if isinstance(err.character, int) else str(err))) from None
        except yaml.YAMLError as err:
            raise MissionError(source, 0, "yaml", _one_line(str(err))) from None
        if root is None:
            raise MissionError(source, 1, "mission", "file is empty; expected a mapping of mission keys")
        return _Converter(loader, source).convert(root, root.start_mark.line + 1, "")
    finally:
        loader.dispose()


MAX_NODES = 100_000  # a mission has a few hundred values; aliases must not blow up


class _Converter:
    def __init__(self, loader, source):
        self.loader = loader
        self.source = source
        self.count = 0
        self.open = set()  # ids of collection nodes being converted (recursive aliases)

    def convert(self, node, key_line, path):
        line = node.start_mark.line + 1
        self.count += 1
        if self.count > MAX_NODES:
            raise MissionError(self.source, line, path or "mission",
                               f"more than {MAX_NODES} values (aliases expanding too far?)")
        if isinstance(node, yaml.ScalarNode):
            value = _construct(self.loader, node, path, self.source)
            return Node("scalar", value, line, key_line, path, self.source)
        if id(node) in self.open:
            raise MissionError(self.source, line, path or "mission", "recursive alias (a value contains itself)")
        self.open.add(id(node))
        try:
            if isinstance(node, yaml.MappingNode):
                return Node("map", self._mapping(node, path), line, key_line, path, self.source)
            items = [self.convert(item, item.start_mark.line + 1, f"{path}[{i}]")
                     for i, item in enumerate(node.value)]
            return Node("seq", items, line, key_line, path, self.source)
        finally:
            self.open.discard(id(node))

    def _mapping(self, node, path):
        out = {}
        for knode, vnode in node.value:
            kline = knode.start_mark.line + 1
            if not isinstance(knode, yaml.ScalarNode):
                raise MissionError(self.source, kline, path or "mission",
                                   "mapping keys must be plain names, not collections")
            key = _construct(self.loader, knode, path, self.source)
            if not isinstance(key, str):
                raise MissionError(self.source, kline, key_path(path, str(key)),
                                   f"key {knode.value!r} must be a string (quote it)")
            cpath = key_path(path, key)
            if key in out:
                raise MissionError(self.source, kline, cpath,
                                   f"duplicate key (first given on line {out[key].key_line})")
            out[key] = self.convert(vnode, kline, cpath)
        return out


def _construct(loader, node, path, source):
    try:
        return loader.construct_object(node, deep=True)
    except yaml.constructor.ConstructorError as err:
        raise MissionError(source, node.start_mark.line + 1, path or "mission",
                           _one_line(err.problem or str(err))) from None
    except ValueError as err:  # e.g. a malformed timestamp
        raise MissionError(source, node.start_mark.line + 1, path or "mission",
                           _one_line(f"cannot read value {node.value!r}: {err}")) from None
