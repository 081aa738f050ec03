// Validates a .glb/.gltf with the Khronos glTF-Validator; prints "FILE: N errors, M warnings"
// (and the messages), exits 1 unless both are zero.
// usage: node validate.mjs FILE
import fs from 'node:fs';
import path from 'node:path';
import validator from 'gltf-validator';

const file = process.argv[2];
const bytes = new Uint8Array(fs.readFileSync(file));
const dir = path.dirname(path.resolve(file));
const report = await validator.validateBytes(bytes, {
  uri: file,
  maxIssues: 50,
  externalResourceFunction: (uri) =>
    Promise.resolve(new Uint8Array(fs.readFileSync(path.join(dir, decodeURIComponent(uri))))),
});
const { numErrors, numWarnings, messages } = report.issues;
console.log(`${file}: ${numErrors} errors, ${numWarnings} warnings`);
for (const m of messages.filter((m) => m.severity <= 1)) console.log(`  ${m.code} ${m.pointer ?? ''}: ${m.message}`);
process.exit(numErrors === 0 && numWarnings === 0 ? 0 : 1);
