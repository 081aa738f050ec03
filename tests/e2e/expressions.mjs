// Animates RobotExpressive's three face expressions (its clips keep their morph weights at 0):
// in every clip, expression k is a sine bump over the k-th third of the clip, as the Rust test
// `a_real_face_keeps_its_robot` does. New accessors go into a second GLB-internal buffer view
// appended to the BIN chunk.
// usage: node expressions.mjs RobotExpressive.glb OUT.glb
import fs from 'node:fs';

const [input, output] = process.argv.slice(2);
const b = fs.readFileSync(input);
const jsonLen = b.readUInt32LE(12);
const j = JSON.parse(b.subarray(20, 20 + jsonLen).toString('utf8'));
const binAt = 20 + jsonLen;
let bin = Buffer.from(b.subarray(binAt + 8, binAt + 8 + b.readUInt32LE(binAt)));
const floats = (acc) => {
  const a = j.accessors[acc], v = j.bufferViews[a.bufferView];
  const at = (v.byteOffset ?? 0) + (a.byteOffset ?? 0);
  return Array.from(new Float32Array(bin.buffer.slice(bin.byteOffset + at, bin.byteOffset + at + 4 * a.count)));
};
for (const anim of j.animations) {
  for (const ch of anim.channels.filter((c) => c.target.path === 'weights')) {
    const smp = anim.samplers[ch.sampler];
    const times = floats(smp.input);
    const end = Math.max(times[times.length - 1] ?? 1, 1e-6);
    const bump = (u, from) => Math.sin(Math.PI * Math.min(Math.max((u - from) * 3, 0), 1));
    const mu = new Float32Array(times.flatMap((t) => [0, 1 / 3, 2 / 3].map((from) => bump(t / end, from))));
    const data = Buffer.from(mu.buffer);
    const offset = Math.ceil(bin.length / 4) * 4;
    bin = Buffer.concat([bin, Buffer.alloc(offset - bin.length), data]);
    j.bufferViews.push({ buffer: 0, byteOffset: offset, byteLength: data.length });
    j.accessors.push({ bufferView: j.bufferViews.length - 1, componentType: 5126, count: mu.length, type: 'SCALAR' });
    smp.output = j.accessors.length - 1;
  }
}
const pad4 = (x, fill) => Buffer.concat([x, Buffer.alloc((4 - (x.length % 4)) % 4, fill)]);
bin = pad4(bin, 0);
j.buffers[0].byteLength = bin.length;
const js = pad4(Buffer.from(JSON.stringify(j)), 0x20);
const head = Buffer.alloc(20), bh = Buffer.alloc(8);
head.write('glTF', 0); head.writeUInt32LE(2, 4); head.writeUInt32LE(20 + js.length + 8 + bin.length, 8);
head.writeUInt32LE(js.length, 12); head.writeUInt32LE(0x4e4f534a, 16);
bh.writeUInt32LE(bin.length, 0); bh.writeUInt32LE(0x004e4942, 4);
fs.writeFileSync(output, Buffer.concat([head, js, bh, bin]));
