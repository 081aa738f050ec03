// Plays the first clip of a glTF in three.js (GLTFLoader + AnimationMixer, three's own CPU
// morphing and skinning) and writes the world-space positions of every animated mesh, in
// scene traversal order (with --by-mesh: in the order of their glTF mesh and primitive indices,
// which stays when a writer moves nodes about), at the union of the clip's keyframe times, as a
// PC2 point cache.
// usage: node play.mjs IN.glb|IN.gltf OUT.pc2 [--by-mesh]
import fs from 'node:fs';
import path from 'node:path';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { DRACOLoader } from 'three/examples/jsm/loaders/DRACOLoader.js';
import { MeshoptDecoder } from 'three/examples/jsm/libs/meshopt_decoder.module.js';
import { Worker as NodeWorker } from 'node:worker_threads';
import { resolveObjectURL } from 'node:buffer';

globalThis.self ??= globalThis;

// DRACOLoader decodes in Web Workers: here a node worker thread runs the same worker source
// (three's Draco decoder and DRACOLoader's worker function, from the Blob URL it makes).
globalThis.Worker ??= class {
  constructor(url) {
    this.onmessage = null;
    this.ready = resolveObjectURL(url).text().then((body) => {
      const w = new NodeWorker(
        "const { parentPort } = require('node:worker_threads');\n" +
          'globalThis.self = globalThis; self.postMessage = (m, t) => parentPort.postMessage(m, t);\n' +
          "parentPort.on('message', (m) => onmessage({ data: m }));\n" + body,
        { eval: true });
      w.on('message', (m) => this.onmessage?.({ data: m }));
      return w;
    });
  }
  postMessage(m, transfer) { this.ready.then((w) => w.postMessage(m, transfer)); }
  terminate() { this.ready.then((w) => w.terminate()); }
};

// One GLB in memory: .gltf buffers (files or data URIs) become a single BIN chunk. Images are
// dropped (there is no DOM here; they do not move vertices).
function toGlb(file) {
  const raw = fs.readFileSync(file);
  let json, bin;
  if (raw.readUInt32LE(0) === 0x46546c67) {
    const jsonLen = raw.readUInt32LE(12);
    json = JSON.parse(raw.subarray(20, 20 + jsonLen).toString('utf8'));
    const binAt = 20 + jsonLen;
    bin = binAt + 8 <= raw.length ? raw.subarray(binAt + 8, binAt + 8 + raw.readUInt32LE(binAt)) : Buffer.alloc(0);
  } else {
    json = JSON.parse(raw.toString('utf8'));
    const chunks = [];
    let size = 0;
    (json.buffers ?? []).forEach((b, i) => {
      const data = b.uri.startsWith('data:')
        ? Buffer.from(b.uri.split(',')[1], 'base64')
        : fs.readFileSync(path.join(path.dirname(file), decodeURIComponent(b.uri)));
      const pad = (4 - (size % 4)) % 4;
      chunks.push(Buffer.alloc(pad), data);
      for (const v of json.bufferViews ?? []) if (v.buffer === i) { v.buffer = 0; v.byteOffset = (v.byteOffset ?? 0) + size + pad; }
      size += pad + data.length;
    });
    bin = Buffer.concat(chunks);
    json.buffers = [{ byteLength: bin.length }];
  }
  delete json.images; delete json.textures; delete json.samplers;
  for (const m of json.materials ?? []) {
    const pbr = m.pbrMetallicRoughness ?? {};
    delete pbr.baseColorTexture; delete pbr.metallicRoughnessTexture;
    delete m.normalTexture; delete m.occlusionTexture; delete m.emissiveTexture;
  }
  const pad4 = (b, fill) => Buffer.concat([b, Buffer.alloc((4 - (b.length % 4)) % 4, fill)]);
  const js = pad4(Buffer.from(JSON.stringify(json)), 0x20);
  const bn = pad4(Buffer.from(bin), 0);
  const head = Buffer.alloc(12), jh = Buffer.alloc(8), bh = Buffer.alloc(8);
  head.writeUInt32LE(0x46546c67, 0); head.writeUInt32LE(2, 4); head.writeUInt32LE(12 + 8 + js.length + 8 + bn.length, 8);
  jh.writeUInt32LE(js.length, 0); jh.writeUInt32LE(0x4e4f534a, 4);
  bh.writeUInt32LE(bn.length, 0); bh.writeUInt32LE(0x004e4942, 4);
  const all = Buffer.concat([head, jh, js, bh, bn]);
  return all.buffer.slice(all.byteOffset, all.byteOffset + all.length);
}

const [input, output, order] = process.argv.slice(2);
const loader = new GLTFLoader();
await MeshoptDecoder.ready;
loader.setMeshoptDecoder(MeshoptDecoder);
// three's own decoder files (its default file: URLs, which FileLoader cannot fetch in node)
const draco = new DRACOLoader();
draco._loadLibrary = async (url, type) => {
  const b = fs.readFileSync(new URL(url));
  return type === 'text' ? b.toString('utf8') : b.buffer.slice(b.byteOffset, b.byteOffset + b.length);
};
loader.setDRACOLoader(draco);
const gltf = await new Promise((ok, fail) => loader.parse(toGlb(input), '', ok, fail));
draco.dispose();
const scene = gltf.scene;
const clip = gltf.animations[0];
const times = clip ? [...new Set(clip.tracks.flatMap((t) => Array.from(t.times)))].sort((a, b) => a - b) : [0];
const meshes = [];
scene.traverse((o) => { if (o.isSkinnedMesh || (o.isMesh && o.morphTargetInfluences?.length)) meshes.push(o); });
if (order === '--by-mesh') {
  const key = (o) => { const a = gltf.parser.associations.get(o); return [a?.meshes ?? -1, a?.primitives ?? 0]; };
  meshes.sort((a, b) => { const [x, y] = [key(a), key(b)]; return x[0] - y[0] || x[1] - y[1]; });
}
const mixer = new THREE.AnimationMixer(scene);
if (clip) { const a = mixer.clipAction(clip); a.setLoop(THREE.LoopOnce); a.clampWhenFinished = true; a.play(); }
const n = meshes.reduce((s, m) => s + m.geometry.attributes.position.count, 0);
const out = new Float32Array(times.length * n * 3);
const v = new THREE.Vector3();
let k = 0;
for (const t of times) {
  mixer.setTime(t);
  scene.updateMatrixWorld(true);
  for (const m of meshes) {
    for (let i = 0; i < m.geometry.attributes.position.count; i++) {
      m.getVertexPosition(i, v).applyMatrix4(m.matrixWorld);
      out[k++] = v.x; out[k++] = v.y; out[k++] = v.z;
    }
  }
}
const header = Buffer.alloc(32);
header.write('POINTCACHE2\0', 0, 'latin1');
header.writeInt32LE(1, 12); header.writeInt32LE(n, 16); header.writeFloatLE(0, 20); header.writeFloatLE(1, 24); header.writeInt32LE(times.length, 28);
fs.writeFileSync(output, Buffer.concat([header, Buffer.from(out.buffer)]));
console.log(JSON.stringify({ input, output, vertices: n, frames: times.length, meshes: meshes.length }));
