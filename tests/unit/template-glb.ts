import { readFileSync } from 'node:fs';

/**
 * The driven mesh of an uncompressed .glb as the runtime sees it: rest positions, the triangle
 * index, UVs and its morph targets (relative deltas) by name. Read directly from the file, so unit
 * tests can use the real template without a browser.
 */
export function readTemplateGlb(path: string, mesh = 'head') {
  const b = readFileSync(path);
  const buf = b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength) as ArrayBuffer;
  const view = new DataView(buf);
  const jsonLen = view.getUint32(12, true);
  const gltf = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 20, jsonLen)));
  const bin = 20 + jsonLen + 8;
  const node = gltf.nodes.find((n: { name?: string; mesh?: number }) => n.name === mesh && n.mesh !== undefined);
  const m = node ? gltf.meshes[node.mesh] : gltf.meshes.find((x: { name?: string }) => x.name === mesh);
  if (!m) throw new Error(`${path} has no mesh ${mesh}`);
  const read = (i: number) => {
    const acc = gltf.accessors[i];
    const bv = gltf.bufferViews[acc.bufferView];
    const width = ({ SCALAR: 1, VEC2: 2, VEC3: 3 } as Record<string, number>)[acc.type];
    const start = bin + (bv.byteOffset ?? 0) + (acc.byteOffset ?? 0);
    if (bv.byteStride && bv.byteStride !== width * 4) throw new Error('interleaved accessors are not read here');
    if (acc.componentType === 5126) return new Float32Array(buf.slice(start, start + acc.count * width * 4));
    if (acc.componentType === 5123) return Uint32Array.from(new Uint16Array(buf.slice(start, start + acc.count * 2)));
    if (acc.componentType === 5125) return new Uint32Array(buf.slice(start, start + acc.count * 4));
    throw new Error(`accessor ${i}: component type ${acc.componentType} (compressed template?)`);
  };
  const prim = m.primitives[0];
  const names: string[] = m.extras?.targetNames ?? [];
  const targets = new Map<string, Float32Array>();
  (prim.targets ?? []).forEach((t: { POSITION: number }, k: number) => targets.set(names[k] ?? `target_${k}`, read(t.POSITION) as Float32Array));
  return {
    restPositions: read(prim.attributes.POSITION) as Float32Array,
    index: read(prim.indices) as Uint32Array,
    uv: prim.attributes.TEXCOORD_0 !== undefined ? (read(prim.attributes.TEXCOORD_0) as Float32Array) : undefined,
    targets,
  };
}
