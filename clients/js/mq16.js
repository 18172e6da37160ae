// Decoder for skinwire's `mq16` frames (see crates/skinwire-service/src/wire/mq16.rs and
// openapi.yaml): q16 frames compressed with meshoptimizer's vertex codec,
// as key frames or residuals against the frames this decoder decoded last.
//
// Usage (browser or node):
//   import { MeshoptDecoder } from 'three/examples/jsm/libs/meshopt_decoder.module.js';
//   import { Mq16Decoder, readQ16 } from './mq16.js';
//   await MeshoptDecoder.ready;
//   const dec = new Mq16Decoder(MeshoptDecoder);
//   const q16 = dec.decode(new Uint8Array(event.data)); // throws Mq16Error
//   const { positions, normals } = readQ16(q16);       // Float32Arrays
//
// A predicted frame whose reference is not the frame this decoder decoded
// last (a lost frame, a late join) throws an Mq16Error with
// `code === 'missing-reference'`; the server sends a viewer only frames
// predicted from what it got (after skipped frames, from the last one it
// received), else key frames.

const MAGIC = 0x31574b53; // "SKW1" little-endian
const FLAG_NORMALS = 2;
const FLAG_Q16 = 4;
const FLAG_MQ16 = 8;
const HEADER = 60; // SKW1 header 16 + q16 box 24 + mq16 fields 20
const BOX = 40;

/** A frame that cannot be decoded; `code` says why. */
export class Mq16Error extends Error {
  constructor(code, message) {
    super(message);
    this.code = code;
  }
}

const CRC_TABLE = (() => {
  const t = new Uint32Array(256);
  for (let n = 0; n < 256; n++) {
    let c = n;
    for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    t[n] = c >>> 0;
  }
  return t;
})();

/** CRC-32 (IEEE), as the server's crc32fast computes it. */
export function crc32(bytes) {
  let c = 0xffffffff;
  for (let i = 0; i < bytes.length; i++) c = CRC_TABLE[(c ^ bytes[i]) & 0xff] ^ (c >>> 8);
  return (c ^ 0xffffffff) >>> 0;
}

/** The q16 box of a frame: [ox, oy, oz, sx, sy, sz] as f32 values. */
function readBox(view) {
  const b = new Array(6);
  for (let i = 0; i < 6; i++) b[i] = view.getFloat32(16 + 4 * i, true);
  return b;
}

/**
 * History positions quantised over box `from`, re-expressed over box `to`:
 * the server's `rebox`, the same f64 operations in the same order.
 */
function rebox(from, to, values, n) {
  if (from.every((v, i) => v === to[i])) return values;
  const out = new Uint16Array(n * 4);
  for (let a = 0; a < 3; a++) {
    const s1 = to[3 + a];
    const k = s1 > 0 ? from[3 + a] / s1 : 0;
    const b = s1 > 0 ? (from[a] - to[a]) / s1 : 0;
    for (let v = 0; v < n; v++) {
      const y = Math.floor(values[v * 4 + a] * k + b + 0.5);
      out[v * 4 + a] = Number.isNaN(y) ? 0 : Math.min(65535, Math.max(0, y));
    }
  }
  return out;
}

export class Mq16Decoder {
  /** `meshopt`: three.js's MeshoptDecoder (or npm meshoptimizer's), ready. */
  constructor(meshopt, maxVertices = 1 << 24) {
    this.meshopt = meshopt;
    this.maxVertices = maxVertices;
    this.history = []; // newest first: { seq, n, normals, box, pos, nrm }
  }

  /** Decodes an mq16 frame into the q16 frame it stands for (a Uint8Array). */
  decode(bytes) {
    if (bytes.length < HEADER) throw new Mq16Error('truncated', `${bytes.length} bytes, ${HEADER} needed`);
    const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
    if (view.getUint32(0, true) !== MAGIC) throw new Mq16Error('layout', 'bad magic');
    const seq = view.getUint32(4, true);
    const n = view.getUint32(8, true);
    const flags = view.getUint32(12, true);
    if ((flags & (FLAG_Q16 | FLAG_MQ16)) !== (FLAG_Q16 | FLAG_MQ16)) throw new Mq16Error('layout', 'not an mq16 frame');
    const normals = (flags & FLAG_NORMALS) !== 0;
    const prediction = bytes[BOX];
    if (prediction > 2) throw new Mq16Error('layout', 'unknown prediction');
    if (bytes[BOX + 1] !== 16) throw new Mq16Error('layout', 'only 16-bit frames are defined');
    if (bytes[BOX + 2] !== 0 || bytes[BOX + 3] !== 0) throw new Mq16Error('layout', 'reserved bytes are not zero');
    const reference = view.getUint32(BOX + 4, true);
    const plen = view.getUint32(BOX + 8, true);
    const nlen = view.getUint32(BOX + 12, true);
    const crc = view.getUint32(BOX + 16, true);
    const need = HEADER + plen + nlen;
    if (bytes.length < need) throw new Mq16Error('truncated', `${bytes.length} bytes, ${need} needed`);
    if (bytes.length > need) throw new Mq16Error('layout', 'bytes after the streams');
    if (normals !== nlen > 0) throw new Mq16Error('layout', 'normal stream does not match the flags');
    if (n > this.maxVertices || n > plen * 128) throw new Mq16Error('layout', 'more vertices than allowed');
    const h = this.history;
    if (prediction === 0) {
      if (reference !== seq) throw new Mq16Error('layout', 'a key frame references itself');
    } else {
      const ok =
        h.length >= prediction &&
        h[0].seq === reference &&
        reference !== seq &&
        (prediction === 1 || ((h[1].seq + 1) >>> 0) === reference) &&
        h.slice(0, prediction).every((f) => f.n === n && f.normals === normals);
      if (!ok) throw new Mq16Error('missing-reference', `frame ${seq} needs frame ${reference} and the ${prediction} before it`);
    }
    const box = readBox(view);
    const stream = (at, len) => {
      const out = new Uint8Array(n * 8);
      try {
        this.meshopt.decodeVertexBuffer(out, n, 8, bytes.subarray(at, at + len));
      } catch (e) {
        throw new Mq16Error('codec', `corrupt stream: ${e.message}`);
      }
      return new Uint16Array(out.buffer);
    };
    const restore = (res, hist) => {
      if (prediction === 0) return res;
      const out = new Uint16Array(n * 4);
      for (let i = 0; i < n * 4; i++) {
        if ((i & 3) === 3) {
          out[i] = res[i];
          continue;
        }
        const p = prediction === 1 ? hist[0][i] : (2 * hist[0][i] - hist[1][i]) & 0xffff;
        out[i] = (res[i] + p) & 0xffff;
      }
      return out;
    };
    const hp = h.slice(0, prediction).map((f) => rebox(f.box, box, f.pos, n));
    const pos = restore(stream(HEADER, plen), hp);
    const nrm = normals ? restore(stream(HEADER + plen, nlen), h.slice(0, prediction).map((f) => f.nrm)) : null;
    const q16 = new Uint8Array(BOX + n * 6 * (normals ? 2 : 1));
    q16.set(bytes.subarray(0, BOX));
    new DataView(q16.buffer).setUint32(12, flags & ~FLAG_MQ16, true);
    const words = new DataView(q16.buffer, BOX);
    let at = 0;
    for (const arr of nrm ? [pos, nrm] : [pos]) {
      for (let v = 0; v < n; v++) {
        if (arr[v * 4 + 3] !== 0) throw new Mq16Error('layout', 'non-zero padding');
        for (let c = 0; c < 3; c++, at += 2) words.setUint16(at, arr[v * 4 + c], true);
      }
    }
    if (crc32(q16) !== crc) throw new Mq16Error('checksum', `frame ${seq} fails its checksum: corrupt`);
    this.history = [{ seq, n, normals, box, pos, nrm }, ...h].slice(0, 2);
    return q16;
  }
}

/** Positions (and normals) of a q16 frame as Float32Arrays. */
export function readQ16(q16) {
  const view = new DataView(q16.buffer, q16.byteOffset, q16.byteLength);
  const n = view.getUint32(8, true);
  const normals = (view.getUint32(12, true) & FLAG_NORMALS) !== 0;
  const box = readBox(view);
  const positions = new Float32Array(n * 3);
  for (let i = 0; i < n * 3; i++) positions[i] = box[i % 3] + view.getUint16(BOX + 2 * i, true) * box[3 + (i % 3)];
  let nrm = null;
  if (normals) {
    nrm = new Float32Array(n * 3);
    for (let i = 0; i < n * 3; i++) nrm[i] = view.getInt16(BOX + 6 * n + 2 * i, true) / 32767;
  }
  return { seq: view.getUint32(4, true), positions, normals: nrm };
}
