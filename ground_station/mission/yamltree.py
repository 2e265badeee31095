"""YAML parsed into a tree that remembers where every value came from.

PyYAML's ``SafeLoader`` composes the node tree (which carries marks); we turn
it into :class:`Node` objects holding the constructed Python value plus the
1-based line of the value, the line of the key (or sequence item) that holds
it and its dotted field path (``tasks[2].position_m``,
``gains.explicit."t1->t5"``). Duplicate keys in a mapping are an error here,
not a silent overwrite as in ``yaml.safe_load``.
"""

import os
import re
import stat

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


class MissionLoader(yaml.SafeLoader):
    """PyYAML's safe loader, with YAML 1.2's floats: ``1e-3`` is a number.

    YAML 1.1 (what PyYAML implements) needs a dot in a float, so ``beta: 1e-3``
    would load as the text "1e-3". A resolver for the exponent forms fixes the
    class; the copy keeps ``yaml.SafeLoader`` itself unchanged for everyone else.
    """


MissionLoader.yaml_implicit_resolvers = {k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
MissionLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+\Z"),
    list("-+0123456789"))


MAX_BYTES = 1 << 20   # a mission is a few kilobytes; a megabyte is a wrong file, not a mission
MAX_DEPTH = 32        # a mission nests four or five levels


def parse_file(path):
    """Read and parse the mission file at ``path`` into a :class:`Node` tree.

    Only a regular file of at most :data:`MAX_BYTES` is read: a FIFO or a
    device (``/dev/zero``) would hang or fill memory, so they are refused by
    what ``stat`` says before anything is read.
    """
    source = str(path)
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                    else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
            raise MissionError(source, 0, "file", f"is {kind}, not a mission file")
        if st.st_size > MAX_BYTES:
            raise MissionError(source, 0, "file", f"is {st.st_size} bytes; a mission file is at most "
                                                  f"{MAX_BYTES} bytes (is this the right file?)")
        with open(path, "rb") as fh:
            data = fh.read(MAX_BYTES + 1)
    except OSError as err:
        raise MissionError(source, 0, "file", f"cannot read: {err.strerror or err}") from None
    if len(data) > MAX_BYTES:       # grew between stat and read
        raise MissionError(source, 0, "file", f"is over {MAX_BYTES} bytes; a mission file is not")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise MissionError(source, line, "yaml", "file is not valid UTF-8 text") from None
    return parse_text(text, source)


def parse_text(text, source):
    try:
        # the reader checks every character when it is made: NUL and control characters
        loader = MissionLoader(text)
    except yaml.reader.ReaderError as err:
        raise MissionError(source, _line_of(text, err.position), "yaml",
                           _one_line(f"unacceptable character #x{err.character:04x} (control "
                                     "characters and NUL are not allowed in a mission)"
                                     if isinstance(err.character, int) else str(err))) from None
    try:
        try:
            root = loader.get_single_node()
        except RecursionError:
            raise MissionError(source, 0, "yaml", f"nested too deeply (a mission nests at most "
                                                  f"{MAX_DEPTH} levels)") from None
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
        return _Converter(loader, source).convert(root, root.start_mark.line + 1, "", 0)
    finally:
        loader.dispose()


MAX_NODES = 100_000  # a mission has a few hundred values; aliases must not blow up


class _Converter:
    def __init__(self, loader, source):
        self.loader = loader
        self.source = source
        self.count = 0
        self.open = set()  # ids of collection nodes being converted (recursive aliases)

    def convert(self, node, key_line, path, depth):
        line = node.start_mark.line + 1
        self.count += 1
        if self.count > MAX_NODES:
            raise MissionError(self.source, line, path or "mission",
                               f"more than {MAX_NODES} values (aliases expanding too far?)")
        if depth > MAX_DEPTH:
            raise MissionError(self.source, line, path or "mission",
                               f"nested more than {MAX_DEPTH} levels deep")
        if isinstance(node, yaml.ScalarNode):
            value = _construct(self.loader, node, path, self.source)
            return Node("scalar", value, line, key_line, path, self.source)
        if id(node) in self.open:
            raise MissionError(self.source, line, path or "mission", "recursive alias (a value contains itself)")
        self.open.add(id(node))
        try:
            if isinstance(node, yaml.MappingNode):
                return Node("map", self._mapping(node, path, depth), line, key_line, path, self.source)
            items = [self.convert(item, item.start_mark.line + 1, f"{path}[{i}]", depth + 1)
                     for i, item in enumerate(node.value)]
            return Node("seq", items, line, key_line, path, self.source)
        finally:
            self.open.discard(id(node))

    def _mapping(self, node, path, depth):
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
            out[key] = self.convert(vnode, kline, cpath, depth + 1)
        return out


_INT_TAG = "tag:yaml.org,2002:int"
_FLOAT_TAG = "tag:yaml.org,2002:float"
_LEADING_ZERO = re.compile(r"[-+]?0[0-9_]+\Z")
MAX_INT = 2 ** 64 - 1     # the widest field is a 64-bit XBee address


def _numeric_surprise(node):
    """Why a YAML 1.1 number reads as something the writer did not mean, or None.

    PyYAML follows YAML 1.1: ``020`` is octal 16 and ``4:00`` is base 60 (240).
    Neither is what a person writing a mission means, and both used to load
    silently; explicit ``0o20``, ``0x10`` and ``0b10`` stay allowed.
    """
    text = node.value
    if node.tag == _INT_TAG and _LEADING_ZERO.match(text):
        return (f"{text!r} has a leading zero, which YAML 1.1 reads as octal "
                f"({int(text.replace('_', ''), 8) if set(text.lstrip('+-')) <= set('01234567_') else '?'}); "
                "a number is written without it, and text (an address) must be quoted")
    if node.tag in (_INT_TAG, _FLOAT_TAG) and ":" in text:
        return f"{text!r} reads as a base-60 number in YAML 1.1; write the plain number or quote it"
    return None


def _construct(loader, node, path, source):
    if isinstance(node, yaml.ScalarNode) and node.tag in (_INT_TAG, _FLOAT_TAG):
        surprise = _numeric_surprise(node)
        if surprise:
            raise MissionError(source, node.start_mark.line + 1, path or "mission", surprise)
        if node.tag == _INT_TAG and len(node.value) > 40:       # before int() of a huge literal
            raise MissionError(source, node.start_mark.line + 1, path or "mission",
                               f"integer of {len(node.value)} characters is too large (at most {MAX_INT})")
    try:
        value = loader.construct_object(node, deep=True)
    except yaml.constructor.ConstructorError as err:
        raise MissionError(source, node.start_mark.line + 1, path or "mission",
                           _one_line(err.problem or str(err))) from None
    except ValueError as err:  # e.g. a malformed timestamp
        raise MissionError(source, node.start_mark.line + 1, path or "mission",
                           _one_line(f"cannot read value {node.value!r}: {err}")) from None
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_INT:
        raise MissionError(source, node.start_mark.line + 1, path or "mission",
                           f"integer {value} is too large (at most {MAX_INT})")
    return value
