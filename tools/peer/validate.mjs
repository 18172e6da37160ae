// Runs the Khronos glTF-Validator on each file given and prints one JSON
// line per file: {"file", "errors", "warnings", "infos", "hints", "messages"}.
// Used by tests/rig_export_validator.rs.
//
//   node tools/peer/validate.mjs a.glb b.glb

import fs from 'node:fs';
import validator from 'gltf-validator';

for (const file of process.argv.slice(2)) {
  const bytes = new Uint8Array(fs.readFileSync(file));
  const report = await validator.validateBytes(bytes, {
    maxIssues: 200,
    externalResourceFunction: (uri) => Promise.reject(new Error(`external resource ${uri}`)),
  });
  const issues = report.issues;
  console.log(
    JSON.stringify({
      file,
      errors: issues.numErrors,
      warnings: issues.numWarnings,
      infos: issues.numInfos,
      hints: issues.numHints,
      messages: issues.messages
        .filter((m) => m.severity <= 1)
        .slice(0, 20)
        .map((m) => `${m.severity === 0 ? 'error' : 'warning'} ${m.code} ${m.pointer ?? ''}: ${m.message}`),
    }),
  );
}
