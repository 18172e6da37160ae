// node --test clients/js/mq16.test.mjs, with MQ16_FRAMES naming a folder
// that tests/wire_mq16.rs wrote (manifest.json plus frames) and
// MESHOPT_DECODER naming three.js's meshopt_decoder.module.js.
import test from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { join } from 'node:path';
import { pathToFileURL } from 'node:url';
import { Mq16Decoder, Mq16Error, readQ16 } from './mq16.js';

const dir = process.env.MQ16_FRAMES;
const decoderPath = process.env.MESHOPT_DECODER;

test('mq16 frames written by the Rust tests decode to their q16 frames', async (t) => {
  assert.ok(dir && decoderPath, 'MQ16_FRAMES and MESHOPT_DECODER must be set');
  const { MeshoptDecoder } = await import(pathToFileURL(decoderPath).href);
  await MeshoptDecoder.ready;
  const manifest = JSON.parse(readFileSync(join(dir, 'manifest.json'), 'utf8'));
  const read = (f) => new Uint8Array(readFileSync(join(dir, f)));
  let decoded = 0;
  let refused = 0;
  for (const viewer of manifest.viewers) {
    await t.test(viewer.name, () => {
      const dec = new Mq16Decoder(MeshoptDecoder);
      for (const f of viewer.frames) {
        const bytes = read(f.mq16);
        if (f.q16) {
          const got = dec.decode(bytes);
          assert.deepEqual(got, read(f.q16), `${f.mq16}: not the q16 frame`);
          const { positions } = readQ16(got);
          assert.ok(positions.every(Number.isFinite), `${f.mq16}: positions`);
          decoded++;
        } else {
          assert.throws(
            () => dec.decode(bytes),
            (e) => e instanceof Mq16Error && (!f.error || e.code === f.error),
            `${f.mq16}: should be refused (${f.error ?? 'any'})`,
          );
          refused++;
        }
      }
    });
  }
  assert.equal(decoded, manifest.decoded, 'frames decoded');
  assert.equal(refused, manifest.refused, 'frames refused');
});
