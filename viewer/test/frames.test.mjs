// node --test viewer/test/frames.test.mjs, with VIEWER_FRAMES naming the
// folder tests/viewer_frames.rs wrote and MESHOPT_DECODER naming three's
// meshopt_decoder.module.js: the page's decoder against the server's
// encoders and the Rust decoder's readings.
import test from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { join } from 'node:path';
import { pathToFileURL } from 'node:url';
import { FrameDecoder, FrameError } from '../frames.js';

const dir = process.env.VIEWER_FRAMES;
const manifest = JSON.parse(readFileSync(join(dir, 'manifest.json'), 'utf8'));
const read = (f) => new Uint8Array(readFileSync(join(dir, f)));
const floats = (f) => new Float32Array(read(f).buffer.slice(0));
const { MeshoptDecoder } = await import(pathToFileURL(process.env.MESHOPT_DECODER).href);
await MeshoptDecoder.ready;

function close(got, want, tol, what) {
  assert.equal(got.length, want.length, `${what}: length`);
  for (let i = 0; i < want.length; i++) {
    if (Math.abs(got[i] - want[i]) > tol * Math.max(1, Math.abs(want[i]))) {
      assert.fail(`${what}[${i}]: ${got[i]} against ${want[i]}`);
    }
  }
}

test('f32 frames: the server\'s floats bit for bit, with and without bounds', () => {
  const dec = new FrameDecoder();
  for (const f of manifest.frames) {
    for (const key of ['f32', 'bounded']) {
      const got = dec.decode(read(f[key]));
      assert.equal(got.seq, f.seq);
      assert.equal(got.encoding, 'f32');
      assert.equal(got.count, manifest.vertices);
      assert.deepEqual(got.positions, floats(f.positions), `${f[key]} positions`);
      assert.deepEqual(got.normals, floats(f.normals), `${f[key]} normals`);
      if (key === 'bounded') assert.deepEqual(Array.from(got.bounds), f.bounds.flat().map(Math.fround));
      else assert.equal(got.bounds, null);
    }
  }
});

test('q16 frames: what the Rust decoder reads, within float rounding', () => {
  const dec = new FrameDecoder();
  for (const f of manifest.frames) {
    const got = dec.decode(read(f.q16));
    assert.equal(got.encoding, 'q16');
    close(got.positions, floats(f.q16_positions), 1e-6, `${f.q16} positions`);
    close(got.normals, floats(f.q16_normals), 1e-6, `${f.q16} normals`);
    // and within the layout's half step of the floats they quantise
    close(got.positions, floats(f.positions), 1e-3, `${f.q16} against f32`);
  }
});

test('an mq16 stream decodes in order to its q16 frames', () => {
  const dec = new FrameDecoder(MeshoptDecoder);
  const q = new FrameDecoder();
  for (const f of manifest.frames) {
    const got = dec.decode(read(f.mq16));
    assert.equal(got.encoding, 'mq16');
    assert.equal(got.seq, f.seq);
    const want = q.decode(read(f.q16));
    assert.deepEqual(got.positions, want.positions, `${f.mq16} positions`);
    assert.deepEqual(got.normals, want.normals, `${f.mq16} normals`);
  }
  // A fresh decoder (a reconnect) cannot take a predicted frame.
  const fresh = new FrameDecoder(MeshoptDecoder);
  assert.throws(() => fresh.decode(read(manifest.frames[3].mq16)), (e) => e.code === 'missing-reference');
});

test('malformed frames are refused with a reason', () => {
  const dec = new FrameDecoder(MeshoptDecoder);
  for (const r of manifest.refused) {
    assert.throws(() => dec.decode(read(r.file)), (e) => e instanceof FrameError && e.code === r.code, r.name);
  }
});
