// SKW1 frames (openapi.yaml, "The SKW1 frame") into Float32Arrays: f32,
// q16 and mq16 (through ./mq16.js). Shared by the page and by the node
// test that decodes frames the Rust tests write (frames.test.mjs).

import { Mq16Decoder, readQ16 } from './mq16.js';

const MAGIC = 0x31574b53; // "SKW1"
export const FLAG_POSITIONS = 1;
export const FLAG_NORMALS = 2;
export const FLAG_Q16 = 4;
export const FLAG_MQ16 = 8;
export const FLAG_BOUNDS = 16;

/** A frame that does not follow its layout; `code` says how. */
export class FrameError extends Error {
  constructor(code, message) {
    super(message);
    this.code = code;
  }
}

/** The 16-byte header: sequence number, vertex count, flags. */
export function readHeader(bytes) {
  if (bytes.length < 16) throw new FrameError('truncated', `${bytes.length} bytes, 16 needed`);
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  if (view.getUint32(0, true) !== MAGIC) throw new FrameError('layout', 'not an SKW1 frame');
  return { seq: view.getUint32(4, true), count: view.getUint32(8, true), flags: view.getUint32(12, true) };
}

/** The encoding a frame's flags name. */
export function encodingOf(flags) {
  if (flags & FLAG_MQ16) return 'mq16';
  return flags & FLAG_Q16 ? 'q16' : 'f32';
}

function floats(bytes, offset, count) {
  const at = bytes.byteOffset + offset;
  if (at % 4 === 0) return new Float32Array(bytes.buffer, at, count);
  return new Float32Array(bytes.slice(offset, offset + 4 * count).buffer);
}

/**
 * Decodes one stream's frames in order. An mq16 stream needs the frames
 * before (`reset()` when the socket is new); f32 and q16 frames stand alone.
 */
export class FrameDecoder {
  /** `meshopt`: three.js's MeshoptDecoder, ready (needed for mq16 only). */
  constructor(meshopt = null, maxVertices = 1 << 22) {
    this.meshopt = meshopt;
    this.maxVertices = maxVertices;
    this.reset();
  }

  reset() {
    this.mq16 = this.meshopt ? new Mq16Decoder(this.meshopt, this.maxVertices) : null;
  }

  /** `{seq, count, encoding, positions, normals, bounds}`; throws FrameError or Mq16Error. */
  decode(bytes) {
    const { seq, count, flags } = readHeader(bytes);
    if (count > this.maxVertices) throw new FrameError('too-large', `${count} vertices, limit ${this.maxVertices}`);
    const encoding = encodingOf(flags);
    const normals = (flags & FLAG_NORMALS) !== 0;
    if (encoding !== 'f32') {
      let q16 = bytes;
      if (encoding === 'mq16') {
        if (!this.mq16) throw new FrameError('no-codec', 'an mq16 frame, and no meshopt decoder');
        q16 = this.mq16.decode(bytes);
      }
      const want = 40 + 6 * count * (normals ? 2 : 1);
      if (q16.length !== want) throw new FrameError('length', `q16 frame of ${q16.length} bytes, ${want} expected`);
      const f = readQ16(q16);
      return { seq, count, encoding, positions: f.positions, normals: f.normals, bounds: null };
    }
    const bounds = (flags & FLAG_BOUNDS) !== 0;
    const want = 16 + 12 * count * (normals ? 2 : 1) + (bounds ? 24 : 0);
    if (bytes.length !== want) throw new FrameError('length', `f32 frame of ${bytes.length} bytes, ${want} expected`);
    return {
      seq,
      count,
      encoding,
      positions: floats(bytes, 16, 3 * count),
      normals: normals ? floats(bytes, 16 + 12 * count, 3 * count) : null,
      bounds: bounds ? floats(bytes, want - 24, 6) : null,
    };
  }
}
