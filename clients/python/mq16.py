"""Decoder for skinwire's `mq16` frames (layout in openapi.yaml and
crates/skinwire-service/src/wire/mq16.rs), on PyPI's `meshopt` (meshoptimizer's vertex codec) and
numpy.

    from mq16 import Mq16Decoder, read_q16
    dec = Mq16Decoder()
    q16 = dec.decode(message_bytes)        # raises Mq16Error
    seq, positions, normals = read_q16(q16)  # (N, 3) float32 arrays

Run as a script, it decodes the frames of a folder that tests/wire_mq16.rs
wrote (manifest.json) and exits non-zero on any mismatch.
"""

import json
import struct
import sys
import zlib
from pathlib import Path

import meshopt
import numpy as np

FLAG_NORMALS, FLAG_Q16, FLAG_MQ16 = 2, 4, 8
BOX, HEADER = 40, 60


class Mq16Error(Exception):
    """A frame that cannot be decoded; `code` says why."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = code


def _rebox(src_box, dst_box, values):
    """The server's `rebox`: history over `src_box` re-expressed over
    `dst_box`, the same f64 operations in the same order."""
    if src_box == dst_box:
        return values
    out = np.zeros_like(values)
    for a in range(3):
        s1 = dst_box[3 + a]
        k = src_box[3 + a] / s1 if s1 > 0 else 0.0
        b = (src_box[a] - dst_box[a]) / s1 if s1 > 0 else 0.0
        y = np.floor(values[:, a].astype(np.float64) * k + b + 0.5)
        out[:, a] = np.clip(np.nan_to_num(y, nan=0.0), 0, 65535).astype(np.uint16)
    return out


class Mq16Decoder:
    """Keeps the last two frames it decoded, for predicted frames."""

    def __init__(self, max_vertices=1 << 24):
        self.max_vertices = max_vertices
        self.history = []  # newest first: (seq, n, normals, box, pos, nrm)

    def decode(self, data: bytes) -> bytes:
        """The q16 frame an mq16 frame stands for."""
        if len(data) < HEADER:
            raise Mq16Error("truncated", f"{len(data)} bytes, {HEADER} needed")
        magic, seq, n, flags = struct.unpack_from("<4sIII", data, 0)
        if magic != b"SKW1":
            raise Mq16Error("layout", "bad magic")
        if flags & (FLAG_Q16 | FLAG_MQ16) != FLAG_Q16 | FLAG_MQ16:
            raise Mq16Error("layout", "not an mq16 frame")
        normals = bool(flags & FLAG_NORMALS)
        prediction, bits, reserved = data[BOX], data[BOX + 1], data[BOX + 2 : BOX + 4]
        if prediction > 2 or bits != 16 or reserved != b"\0\0":
            raise Mq16Error("layout", "unknown prediction, bits or reserved bytes")
        reference, plen, nlen, crc = struct.unpack_from("<IIII", data, BOX + 4)
        need = HEADER + plen + nlen
        if len(data) < need:
            raise Mq16Error("truncated", f"{len(data)} bytes, {need} needed")
        if len(data) > need:
            raise Mq16Error("layout", "bytes after the streams")
        if normals != (nlen > 0):
            raise Mq16Error("layout", "normal stream does not match the flags")
        if n > self.max_vertices or n > plen * 128:
            raise Mq16Error("layout", "more vertices than allowed")
        h = self.history
        if prediction == 0:
            if reference != seq:
                raise Mq16Error("layout", "a key frame references itself")
        else:
            ok = (
                len(h) >= prediction
                and h[0][0] == reference
                and reference != seq
                and (prediction == 1 or (h[1][0] + 1) & 0xFFFFFFFF == reference)
                and all(f[1] == n and f[2] == normals for f in h[:prediction])
            )
            if not ok:
                raise Mq16Error("missing-reference", f"frame {seq} needs frame {reference}")
        box = list(struct.unpack_from("<6f", data, 16))

        def stream(at, length):
            try:
                raw = meshopt.decode_vertex_buffer(data[at : at + length], n, 8)
            except Exception as e:  # the codec refuses malformed streams
                raise Mq16Error("codec", f"corrupt stream: {e}") from e
            return np.ascontiguousarray(raw).view("<u2").reshape(n, 4)

        def restore(res, hist):
            if prediction == 0:
                return res
            pred = hist[0] if prediction == 1 else (2 * hist[0].astype(np.int64) - hist[1]) & 0xFFFF
            return ((res.astype(np.int64) + pred) & 0xFFFF).astype(np.uint16)

        hp = [_rebox(f[3], box, f[4]) for f in h[:prediction]]
        pos = restore(stream(HEADER, plen), hp)
        nrm = restore(stream(HEADER + plen, nlen), [f[5] for f in h[:prediction]]) if normals else None
        arrays = [pos] if nrm is None else [pos, nrm]
        if any(a[:, 3].any() for a in arrays):
            raise Mq16Error("layout", "non-zero padding")
        head = bytearray(data[:BOX])
        struct.pack_into("<I", head, 12, flags & ~FLAG_MQ16)
        q16 = bytes(head) + b"".join(a[:, :3].astype("<u2").tobytes() for a in arrays)
        if zlib.crc32(q16) != crc:
            raise Mq16Error("checksum", f"frame {seq} fails its checksum: corrupt")
        self.history = [(seq, n, normals, box, pos, nrm)] + h[:1]
        return q16


def read_q16(q16: bytes):
    """(seq, positions, normals or None) of a q16 frame, as float32 arrays."""
    _, seq, n, flags = struct.unpack_from("<4sIII", q16, 0)
    box = np.array(struct.unpack_from("<6f", q16, 16), dtype=np.float32)
    q = np.frombuffer(q16, dtype="<u2", count=n * 3, offset=BOX).reshape(n, 3)
    positions = box[:3] + q.astype(np.float32) * box[3:]
    normals = None
    if flags & FLAG_NORMALS:
        s = np.frombuffer(q16, dtype="<i2", count=n * 3, offset=BOX + 6 * n).reshape(n, 3)
        normals = s.astype(np.float32) / 32767
    return seq, positions, normals


def main(folder):
    folder = Path(folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    decoded = refused = 0
    for viewer in manifest["viewers"]:
        dec = Mq16Decoder()
        for f in viewer["frames"]:
            data = (folder / f["mq16"]).read_bytes()
            if f.get("q16"):
                got = dec.decode(data)
                if got != (folder / f["q16"]).read_bytes():
                    sys.exit(f"{viewer['name']}: {f['mq16']} is not its q16 frame")
                read_q16(got)
                decoded += 1
            else:
                try:
                    dec.decode(data)
                except Mq16Error as e:
                    if f.get("error") and e.code != f["error"]:
                        sys.exit(f"{f['mq16']}: refused as {e.code}, expected {f['error']}")
                    refused += 1
                else:
                    sys.exit(f"{f['mq16']}: decoded, expected a refusal")
    if (decoded, refused) != (manifest["decoded"], manifest["refused"]):
        sys.exit(f"decoded {decoded}, refused {refused}; manifest says otherwise")
    print(f"python: {decoded} frames decoded, {refused} refused")


if __name__ == "__main__":
    main(sys.argv[1])
