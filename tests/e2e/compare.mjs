// Compares two PC2 caches of the same size: prints {"erms", "rms", "max", "diag"} with
// ERMS = 100·‖A−B‖_F/√(3NP) (the definition skinfit reports) and diag the bounding-box
// diagonal of REF's first frame.
// usage: node compare.mjs REF.pc2 TEST.pc2
import fs from 'node:fs';

function read(file) {
  const b = fs.readFileSync(file);
  if (b.subarray(0, 12).toString('latin1') !== 'POINTCACHE2\0') throw new Error(`${file}: not a PC2 file`);
  const n = b.readInt32LE(16), p = b.readInt32LE(28);
  return { n, p, data: new Float32Array(b.buffer.slice(b.byteOffset + 32, b.byteOffset + 32 + n * p * 12)) };
}
const [a, b] = process.argv.slice(2).map(read);
if (a.n !== b.n || a.p !== b.p) { console.error(`sizes differ: ${a.n}×${a.p} vs ${b.n}×${b.p}`); process.exit(1); }
let sq = 0, max = 0;
for (let i = 0; i < a.data.length; i += 3) {
  let d = 0;
  for (let c = 0; c < 3; c++) d += (a.data[i + c] - b.data[i + c]) ** 2;
  sq += d; max = Math.max(max, Math.sqrt(d));
}
const rms = Math.sqrt(sq / a.data.length);
const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
for (let i = 0; i < 3 * a.n; i++) { lo[i % 3] = Math.min(lo[i % 3], a.data[i]); hi[i % 3] = Math.max(hi[i % 3], a.data[i]); }
const diag = Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
console.log(JSON.stringify({ erms: 100 * rms, rms, max, diag }));
