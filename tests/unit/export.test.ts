import { beforeAll, describe, expect, it } from 'vitest';
import { resolve } from 'node:path';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { createArkitSolver } from '../../src/face/arkit-solve';
import { AnimationRecord } from '../../src/player/animation-record';
import { decodeFramesFile, encodeFramesFile } from '../../src/export/frames-file';
import { GLTF_CLIP_ARKIT, GLTF_CLIP_VERTICES, GLTF_NODE_ARKIT, GLTF_NODE_VERTICES, MAX_VERTEX_ANIMATION_FRAMES, exportAnimationGltf } from '../../src/export/gltf-export';
import { MODEL_DIR, loadGolden } from './golden';
import { readTemplateGlb } from './template-glb';

const template = readTemplateGlb(resolve(MODEL_DIR, 'template.glb'));
const solver = createArkitSolver(template);

/** The model's golden streaming run (23 frames), recorded as the demo records a playback. */
function goldenRecord(): AnimationRecord {
  const { index, f32 } = loadGolden();
  const all = f32(index.stream.frames);
  const n = template.restPositions.length;
  const record = new AnimationRecord({ fps: 30, rest: template.restPositions });
  // The golden run's frame 0 is the template; the worker sends the rest in steps of 8.
  for (let first = 1; first < all.length / n; first += 8) record.push(first, all.subarray(first * n, Math.min(all.length, (first + 8) * n)));
  return record;
}

beforeAll(() => {
  // GLTFExporter hands its output through FileReader, which Node lacks; Blob does the same job.
  if (typeof (globalThis as { FileReader?: unknown }).FileReader === 'undefined') {
    (globalThis as unknown as { FileReader: unknown }).FileReader = class {
      result: ArrayBuffer | string | null = null;
      onloadend: (() => void) | null = null;
      readAsArrayBuffer(blob: Blob) { void blob.arrayBuffer().then((b) => { this.result = b; this.onloadend?.(); }); }
    };
  }
});

describe('AnimationRecord', () => {
  it('keeps frames in order, starting with the rest pose, and solves their weights once', () => {
    const record = goldenRecord();
    expect(record.frameCount).toBe(23);
    expect(record.frame(0)).toBe(template.restPositions);
    const w = record.weights(solver);
    expect(w).toHaveLength(23);
    expect(record.weights(solver)[5]).toBe(w[5]); // cached, not re-solved
    expect(() => record.push(30, new Float32Array(template.restPositions.length))).toThrow(/expected frame 23, got 30/);
  });

  it('stops at its cap and says so', () => {
    const record = new AnimationRecord({ fps: 30, rest: new Float32Array(3), maxSeconds: 1 });
    record.push(1, new Float32Array(3 * 40));
    expect(record.frameCount).toBe(31);
    expect(record.truncated).toBe(true);
    record.push(41, new Float32Array(3)); // later frames are dropped quietly: the flag says it
    expect(record.frameCount).toBe(31);
  });
});

describe('frames file', () => {
  it('round-trips vertices, weights and names', async () => {
    const record = goldenRecord();
    const frames = record.allFrames(), weights = record.weights(solver);
    const blob = encodeFramesFile({ fps: 30, frames, weights, names: solver.names, model: 'default' });
    const file = decodeFramesFile(await blob.arrayBuffer());
    expect(blob.size).toBe(file.header.arrays.arkit_weights.offset + 23 * 52 * 4);
    expect(file.header.arrays.arkit_weights.offset).toBe(file.header.arrays.vertices.offset + 23 * 8082 * 4);
    expect(file.header).toMatchObject({ format: 'facepolicy-frames', version: 1, fps: 30, frame_count: 23, vertex_count: 2694, model: 'default' });
    expect(file.header.arkit_names).toEqual([...solver.names]);
    expect(file.header.arrays.vertices.offset % 4).toBe(0);
    for (const k of [0, 7, 22]) {
      expect(file.vertices.subarray(k * 8082, (k + 1) * 8082)).toEqual(frames[k]);
      expect(file.arkitWeights!.subarray(k * 52, (k + 1) * 52)).toEqual(weights[k]);
    }
  });

  it('is read by numpy with the documented few lines', async () => {
    const { runPython } = await import('./python');
    const record = goldenRecord();
    const blob = encodeFramesFile({ fps: 30, frames: record.allFrames(), weights: record.weights(solver), names: solver.names });
    const bytes = [...new Uint8Array(await blob.arrayBuffer())];
    // The reader from docs/export.md, fed the bytes.
    const out = runPython<{ fps: number; shape: number[]; wshape: number[]; v: number; w: number; jaw: string }>(`
raw = bytes(inp)
assert raw[:8] == b'FPFRAMES'
n = int.from_bytes(raw[12:16], 'little')
header = json.loads(raw[16:16 + n])
arrays = {k: np.frombuffer(raw, '<f4', int(np.prod(a['shape'])), a['offset']).reshape(a['shape']) for k, a in header['arrays'].items()}
print(json.dumps({'fps': header['fps'], 'shape': list(arrays['vertices'].shape), 'wshape': list(arrays['arkit_weights'].shape),
  'v': float(arrays['vertices'][7, 100, 1]), 'w': float(arrays['arkit_weights'][7, 24]), 'jaw': header['arkit_names'][24]}))
`, bytes);
    expect(out).toMatchObject({ fps: 30, shape: [23, 2694, 3], wshape: [23, 52], jaw: 'jawOpen' });
    expect(out.v).toBe(record.frame(7)[100 * 3 + 1]);
    expect(out.w).toBe(record.weights(solver)[7][24]);
  });

  it('refuses what is not a frames file', () => {
    expect(() => decodeFramesFile(new TextEncoder().encode('RIFF....WAVEfmt ').buffer)).toThrow(/does not start with "FPFRAMES"/);
    expect(() => encodeFramesFile({ fps: 30, frames: [] })).toThrow(/no animation to save/);
  });
});

describe('glTF export', () => {
  it('loads back in three.js with the same frames, motion and ARKit weights', async () => {
    const record = goldenRecord();
    const frames = record.allFrames(), weights = record.weights(solver);
    const glb = await exportAnimationGltf({ template, frames, fps: 30, weights, names: solver.names });
    const gltf = await new GLTFLoader().parseAsync(glb, '');
    const arkit = gltf.scene.getObjectByName(GLTF_NODE_ARKIT) as THREE.Mesh;
    const verts = gltf.scene.getObjectByName(GLTF_NODE_VERTICES) as THREE.Mesh;
    expect(Object.keys(arkit.morphTargetDictionary!)).toEqual([...solver.names]);
    expect(verts.morphTargetInfluences).toHaveLength(23);
    const clip = (name: string) => gltf.animations.find((a) => a.name === name)!;
    expect(clip(GLTF_CLIP_ARKIT).duration).toBeCloseTo(22 / 30, 5);
    expect(clip(GLTF_CLIP_VERTICES).duration).toBeCloseTo(22 / 30, 5);

    // Play both clips with three.js's mixer and pose each mesh as a renderer would.
    const mixer = new THREE.AnimationMixer(gltf.scene);
    for (const name of [GLTF_CLIP_ARKIT, GLTF_CLIP_VERTICES]) {
      // The last key ends the clip: hold it there rather than loop back to the first.
      const action = mixer.clipAction(clip(name)).setLoop(THREE.LoopOnce, 1);
      action.clampWhenFinished = true;
      action.play();
    }
    const posed = (mesh: THREE.Mesh) => {
      const g = mesh.geometry;
      const base = g.getAttribute('position');
      const out = new Float32Array(base.count * 3);
      for (let i = 0; i < base.count * 3; i++) out[i] = (base.array as Float32Array)[i];
      mesh.morphTargetInfluences!.forEach((w, t) => {
        if (w === 0) return;
        const m = g.morphAttributes.position![t].array as Float32Array;
        for (let i = 0; i < out.length; i++) out[i] += w * m[i];
      });
      return out;
    };
    let worstVertex = 0, worstWeight = 0;
    for (let k = 0; k < frames.length; k++) {
      mixer.setTime((k + 0.25) / 30); // STEP holds frame k; LINEAR is a quarter of the way to k + 1
      const v = posed(verts);
      for (let i = 0; i < v.length; i++) worstVertex = Math.max(worstVertex, Math.abs(v[i] - frames[k][i]));
      const next = weights[Math.min(k + 1, frames.length - 1)];
      arkit.morphTargetInfluences!.forEach((w, j) => {
        const expected = k + 1 < frames.length ? 0.75 * weights[k][j] + 0.25 * next[j] : weights[k][j];
        worstWeight = Math.max(worstWeight, Math.abs(w - expected));
      });
    }
    expect(worstVertex).toBeLessThan(1e-6); // metres: float32 of the deltas
    expect(worstWeight).toBeLessThan(1e-5);
  });

  it('refuses a vertex animation beyond its frame limit, and writes the ARKit one alone', async () => {
    const long = Array.from({ length: MAX_VERTEX_ANIMATION_FRAMES + 1 }, () => template.restPositions);
    await expect(exportAnimationGltf({ template, frames: long, fps: 30 })).rejects.toThrow(/901 frames \(30.0 s\).*at most 900.*vertexAnimation: false/);
    const w = long.map(() => new Float32Array(52));
    const glb = await exportAnimationGltf({ template, frames: long, fps: 30, weights: w, names: solver.names, vertexAnimation: false });
    const gltf = await new GLTFLoader().parseAsync(glb, '');
    expect(gltf.scene.getObjectByName(GLTF_NODE_VERTICES)).toBeUndefined();
    expect(gltf.animations.map((a) => a.name)).toEqual([GLTF_CLIP_ARKIT]);
  });
});
