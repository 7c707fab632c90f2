"""SolveRequest bytes built with numpy instead of protobuf messages.

solve_many sends thousands of contacts per call; filling a message field by
field and serializing it costs far more than the solve's own share of the
call on the client. Here one record per contact (and one per wrench) holds
the protobuf tags as constant bytes and the doubles in place, filled for
every candidate at once; the bytes protobuf leaves out (zero doubles, absent
optional messages) are then dropped, so the result is byte for byte what
SerializeToString writes, and sizes, chunks and graspd's limits see the same
messages as before.
"""

from __future__ import annotations

from typing import List, NamedTuple, Optional, Sequence, Union

import numpy as np

from graspclient._proto import pb

_VARINT, _I64, _LEN = 0, 1, 2

# proto3 drops a double whose bits are all zero; whether -0.0 counts as zero
# changed between protobuf releases, so ask the one installed.
_SIGNIFICANT_BITS = np.uint64(0xFFFF_FFFF_FFFF_FFFF if pb.Vec3(x=-0.0).ByteSize()
                              else 0x7FFF_FFFF_FFFF_FFFF)

_SHORT_VARINTS = [bytes([v]) for v in range(0x80)]


def varint(value: int) -> bytes:
    """value (>= 0) as a protobuf varint: 7 bits a byte, low bits first."""
    if value < 0x80:
        return _SHORT_VARINTS[value]
    if value < 0x4000:  # most requests' lengths
        return bytes(((value & 0x7F) | 0x80, value >> 7))
    out = bytearray()
    while value >= 0x80:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _varint_sizes(values: np.ndarray) -> np.ndarray:
    sizes = np.ones_like(values)
    for bits in range(7, 64, 7):
        sizes += values >= (1 << bits)
    return sizes


def _key(number: int, wire_type: int) -> int:
    return (number << 3) | wire_type


class ContactArrays(NamedTuple):
    """A grasp's checked contacts: (k, 3) float arrays (tangents and
    bitangents None when absent), k ContactModel numbers, and (k,) float
    arrays or one float for every contact."""

    positions: np.ndarray
    normals: np.ndarray
    tangents: Optional[np.ndarray]
    bitangents: Optional[np.ndarray]
    models: List[int]
    friction: Union[float, np.ndarray]
    torsion: Union[float, np.ndarray]
    max_normal_force: Union[float, np.ndarray]


class _Double(NamedTuple):
    number: int


class _Enum(NamedTuple):
    number: int  # values below 128: one byte


class _Message(NamedTuple):
    number: int
    fields: tuple
    length_bytes: int = 1  # room for the length varint: its content's most bytes
    optional: bool = False


def _vec3(number: int, optional: bool = False) -> _Message:
    return _Message(number, (_Double(1), _Double(2), _Double(3)), optional=optional)


class _Record:
    """A message field laid out with every field written at a fixed offset, as
    a packed numpy dtype; encode() fills one record per row and keeps the
    bytes protobuf would write."""

    def __init__(self, message: _Message):
        self.template = bytearray()
        self.doubles: List[int] = []  # offsets of the values, in field order
        self.enums: List[int] = []
        self.optionals: List[range] = []  # byte spans of the optional messages
        self.tree = self._layout(message)
        self.size = len(self.template)
        self.dtype = np.dtype({
            "names": [f"d{i}" for i in range(len(self.doubles))]
            + [f"e{i}" for i in range(len(self.enums))],
            "formats": ["<f8"] * len(self.doubles) + ["u1"] * len(self.enums),
            "offsets": self.doubles + self.enums, "itemsize": self.size})

    def _layout(self, message: _Message):
        """Appends the message's bytes to the template; returns its node:
        (start, length_bytes, optional index or None, children), where a
        child is a node or ("double", index) or ("enum", index)."""
        start = len(self.template)
        self.template.append(_key(message.number, _LEN))
        self.template.extend(bytes(message.length_bytes))
        children = []
        for field in message.fields:
            if isinstance(field, _Message):
                children.append(self._layout(field))
            elif isinstance(field, _Enum):
                self.template.append(_key(field.number, _VARINT))
                children.append(("enum", len(self.enums)))
                self.enums.append(len(self.template))
                self.template.append(0)
            else:
                self.template.append(_key(field.number, _I64))
                children.append(("double", len(self.doubles)))
                self.doubles.append(len(self.template))
                self.template.extend(bytes(8))
        optional = None
        if message.optional:
            optional = len(self.optionals)
            self.optionals.append(range(start, len(self.template)))
        return (start, message.length_bytes, optional, children)

    def encode(self, doubles: np.ndarray, enums: Optional[np.ndarray] = None,
               present: Optional[np.ndarray] = None):
        """The bytes of n such fields, one after the other, and each one's
        size: doubles (number of doubles, n) in layout order; enums (number
        of enums, n), each below 128; present (number of optional messages,
        n) bool."""
        n = doubles.shape[1]
        records = np.empty(n, self.dtype)
        raw = records.view(np.uint8).reshape(n, self.size)
        raw[:] = np.frombuffer(bytes(self.template), np.uint8)
        keep = np.ones((n, self.size), bool)
        written = (doubles.view(np.uint64) & _SIGNIFICANT_BITS) != 0
        for i, (offset, values) in enumerate(zip(self.doubles, doubles)):
            records[f"d{i}"] = values
            keep[:, offset - 1:offset + 8] = written[i, :, None]
        for i, values in enumerate(() if enums is None else enums):
            records[f"e{i}"] = values
        for span, flags in zip(self.optionals, () if present is None else present):
            keep[:, span.start:span.stop] &= flags[:, None]
        sizes = self._lengths(self.tree, raw, keep, written, present)
        return raw[keep], sizes

    def _lengths(self, node, raw, keep, written, present) -> np.ndarray:
        """Writes the length varints of the node's message and of those
        inside it; returns the bytes it takes in each row (0 when absent)."""
        start, length_bytes, optional, children = node
        content = np.zeros(raw.shape[0], np.int64)
        for child in children:
            if child[0] == "double":
                content += 9 * written[child[1]]
            elif child[0] == "enum":
                content += 2
            else:
                content += self._lengths(child, raw, keep, written, present)
        if length_bytes == 1:
            raw[:, start + 1] = content
            size = 2 + content
        else:  # two varint bytes at most, the second only past 127
            long = content >= 0x80
            raw[:, start + 1] = np.where(long, (content & 0x7F) | 0x80, content)
            raw[:, start + 2] = content >> 7
            keep[:, start + 2] &= long
            size = 2 + long + content
        return size if optional is None else size * present[optional]


def _contact(tangent: bool, bitangent: bool) -> _Message:
    """A Grasp.contacts field (a Contact), with room for the optional frame
    vectors only when some contact of the call has them. With both, a
    contact takes up to 145 bytes: two length bytes."""
    frames = ((_vec3(3, optional=True),) if tangent else ()) + \
        ((_vec3(4, optional=True),) if bitangent else ())
    return _Message(2, (_vec3(1), _vec3(2)) + frames +
                    (_Enum(5), _Double(6), _Double(7), _Double(8)), length_bytes=2)


_CONTACTS = {(t, b): _Record(_contact(t, b)) for t in (False, True) for b in (False, True)}
_WRENCH = _Record(_Message(2, (_vec3(1), _vec3(2))))  # a SolveRequest.wrench field
# SolveBatchRequest.requests, SolveRequest.grasp and Grasp.id are all field 1.
_FIELD_1 = bytes([_key(1, _LEN)])
_OPTIONS = bytes([_key(3, _LEN)])


def length_delimited(key: bytes, content: bytes) -> bytes:
    return b"".join((key, varint(len(content)), content))


def _contact_columns(grasps: Sequence[ContactArrays]):
    """The Contact record to use and its inputs for every contact of every
    grasp: doubles (15, m, or 12 or 9 without tangents or bitangents) in the
    record's order, models (1, m), tangent and/or bitangent presence (0 to
    2, m), and where each grasp's contacts start (n + 1 offsets)."""
    starts = np.zeros(len(grasps) + 1, np.int64)
    np.cumsum([len(g.models) for g in grasps], out=starts[1:])
    m = int(starts[-1])
    frames = ([g.tangents for g in grasps], [g.bitangents for g in grasps])
    given = tuple(any(v is not None for v in vectors) for vectors in frames)
    record = _CONTACTS[given]
    frames = [vectors for vectors, any_given in zip(frames, given) if any_given]
    doubles = np.zeros((9 + 3 * len(frames), m))
    present = np.zeros((len(frames), m), bool)
    if m == 0:
        return record, doubles, np.zeros((1, 0), np.uint8), present, starts
    doubles[0:3] = np.concatenate([g.positions for g in grasps]).T
    doubles[3:6] = np.concatenate([g.normals for g in grasps]).T
    for row, vectors in enumerate(frames):
        first = 6 + 3 * row
        for i in (i for i, v in enumerate(vectors) if v is not None):
            doubles[first:first + 3, starts[i]:starts[i + 1]] = vectors[i].T
            present[row, starts[i]:starts[i + 1]] = True
    counts = np.diff(starts)
    for row, name in zip(range(len(doubles) - 3, len(doubles)),
                         ("friction", "torsion", "max_normal_force")):
        values = [getattr(g, name) for g in grasps]
        if all(isinstance(v, float) for v in values):
            doubles[row] = np.repeat(values, counts)
        else:
            doubles[row] = np.concatenate([np.full(k, v) if isinstance(v, float) else v
                                           for v, k in zip(values, counts)])
    models = np.array([code for g in grasps for code in g.models], np.uint8).reshape(1, m)
    return record, doubles, models, present, starts


class SolveRequests:
    """Serialized SolveRequests: item i is grasps[i], with the UTF-8 id
    ids[i], under (forces[i], torques[i]) ((n, 3) arrays), with the
    serialized SolveOptions options[i]; the bytes protobuf would write,
    held as parts until batch() joins some into a SolveBatchRequest."""

    def __init__(self, grasps: Sequence[ContactArrays], ids: Sequence[bytes],
                 forces: np.ndarray, torques: np.ndarray, options: Sequence[bytes]):
        record, doubles, models, present, starts = _contact_columns(grasps)
        contacts, contact_sizes = record.encode(doubles, models, present)
        contact_ends = np.zeros(len(contact_sizes) + 1, np.int64)
        np.cumsum(contact_sizes, out=contact_ends[1:])
        contact_ends = contact_ends[starts]
        wrenches, wrench_sizes = _WRENCH.encode(np.concatenate((forces.T, torques.T)))
        self._contacts = memoryview(contacts.tobytes())
        self._wrenches = memoryview(wrenches.tobytes())
        self._contact_ends = contact_ends.tolist()
        self._wrench_ends = [0] + np.cumsum(wrench_sizes).tolist()
        self._ids = [length_delimited(_FIELD_1, i) if i else b"" for i in ids]
        fields = {}  # most calls share one options message
        self._options = [fields.get(o) or fields.setdefault(o, length_delimited(_OPTIONS, o))
                         for o in options]
        grasp_sizes = np.fromiter(map(len, self._ids), np.int64, len(ids)) + np.diff(contact_ends)
        self._grasp_sizes = grasp_sizes.tolist()
        self.sizes: List[int] = (
            1 + _varint_sizes(grasp_sizes) + grasp_sizes + wrench_sizes
            + np.fromiter(map(len, self._options), np.int64, len(ids))).tolist()

    def batch(self, items: range) -> bytes:
        """The serialized SolveBatchRequest of these items."""
        parts = []
        contact_ends, wrench_ends = self._contact_ends, self._wrench_ends
        for i in items:
            parts += (_FIELD_1, varint(self.sizes[i]), _FIELD_1, varint(self._grasp_sizes[i]),
                      self._ids[i], self._contacts[contact_ends[i]:contact_ends[i + 1]],
                      self._wrenches[wrench_ends[i]:wrench_ends[i + 1]], self._options[i])
        return b"".join(parts)
