import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import * as ort from 'onnxruntime-web';
import { describe, expect, it } from 'vitest';
import { readArticulationWeights, readClosurePose, validateManifest } from '../../src/core/manifest';
import { gaussianNoise, PolicyStream } from '../../src/core/policy';
import { GraphClock } from '../../workers/graph-clock';
import { OrtGraphs, type GraphBuffers } from '../../workers/ort-graphs';
import { loadGolden, MODEL_DIR, readBuffer } from './golden';

ort.env.wasm.numThreads = 1;

// The per-part split that the worker sends with every step (benchmarks read it).
describe('GraphClock', () => {
  it('times each graph call of a step without changing what the step computes', async () => {
    const manifest = validateManifest(JSON.parse(readFileSync(resolve(MODEL_DIR, 'manifest.json'), 'utf8')), 'manifest.json');
    // The shipped model as the worker runs it: a guided model's detector and pose too, which the clock times as well.
    const buffers: GraphBuffers = {
      audio_encoder: readBuffer(resolve(MODEL_DIR, manifest.graphs.audio_encoder.file)),
      perception: readBuffer(resolve(MODEL_DIR, manifest.graphs.perception.file)),
      denoiser: readBuffer(resolve(MODEL_DIR, manifest.graphs.denoiser.file)),
      ...(manifest.graphs.closure ? { closure: readBuffer(resolve(MODEL_DIR, manifest.graphs.closure.file)) } : {}),
    };
    const poseFile = manifest.closure?.pose.file;
    const closurePose = poseFile ? readClosurePose(manifest, readBuffer(resolve(MODEL_DIR, poseFile)), poseFile) : undefined;
    // A model with an articulation gain (contract section 6b) needs its weights too.
    const weightsFile = manifest.articulation?.weights.file;
    const articulationWeights = weightsFile ? readArticulationWeights(readBuffer(resolve(MODEL_DIR, weightsFile)), manifest.vertex_count, weightsFile) : undefined;
    const graphs = await OrtGraphs.create(ort, manifest, buffers, 'wasm');
    const golden = loadGolden();
    const s = golden.index.stream;
    const template = golden.f32(s.steps[0].states as string).slice(0, manifest.vertex_count * 3);
    const window = golden.f32(s.steps[0].audio_window as string);

    const plain = new PolicyStream(manifest, template, graphs, gaussianNoise(3), { closurePose, articulationWeights });
    const clock = new GraphClock(graphs);
    const timed = new PolicyStream(manifest, template, clock, gaussianNoise(3), { closurePose, articulationWeights });
    plain.ddimSteps = timed.ddimSteps = 4;
    const expected = await plain.step(window);
    const t0 = performance.now();
    const frames = await timed.step(window);
    const stepMs = performance.now() - t0;

    expect(Array.from(frames)).toEqual(Array.from(expected));
    const p = clock.parts(stepMs);
    expect(p.denoiserCallMs).toHaveLength(4);
    expect(p.denoiserMs).toBeCloseTo(p.denoiserCallMs.reduce((a, b) => a + b, 0), 9);
    // closureMs exactly when the model has a detector, and then it ran.
    expect(p.closureMs !== undefined).toBe(manifest.graphs.closure !== undefined);
    for (const ms of [p.audioEncoderMs, p.perceptionMs, ...p.denoiserCallMs, ...(p.closureMs === undefined ? [] : [p.closureMs]), p.otherMs]) expect(ms).toBeGreaterThan(0);
    expect(p.audioEncoderMs + p.perceptionMs + p.denoiserMs + (p.closureMs ?? 0) + p.otherMs).toBeCloseTo(stepMs, 6);
    await graphs.release();
  });

  it('passes a failing call\'s error through', async () => {
    const failing = { encodeAudio: () => Promise.reject(new Error('session lost')), observe: () => Promise.reject(new Error('x')), predictNoise: () => Promise.reject(new Error('x')) };
    await expect(new GraphClock(failing).encodeAudio(new Float32Array(4))).rejects.toThrow('session lost');
  });
});
