import { expect, test, type Page } from '@playwright/test';
import { execFileSync } from 'node:child_process';
import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { validateBytes } from 'gltf-validator';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { applyArkitWeights, arkitResidual, createArkitSolver, solveArkitWeights } from '../../src/face/arkit-solve';
import { MouthMeter } from '../../src/face/mouth';
import { decodeFramesFile } from '../../src/export/frames-file';
import { GLTF_CLIP_ARKIT, GLTF_CLIP_VERTICES, GLTF_NODE_ARKIT, GLTF_NODE_VERTICES } from '../../src/export/gltf-export';
import { readTemplateGlb } from '../unit/template-glb';
import { MODEL_DIR, dropFile, fixture, hook, manifestJson, readPcm16, waitReady } from './helpers';

// Software WebGL on a busy 2-core machine draws a few frames a second; a smaller page helps.
test.use({ viewport: { width: 800, height: 500 } });

const manifest = manifestJson();
const template = readTemplateGlb(resolve(MODEL_DIR, manifest.template.file), manifest.template.mesh);
const median = (a: ArrayLike<number>) => { const s = Array.from(a).sort((x, y) => x - y); return s[Math.floor(s.length / 2)]; };

async function playToEnd(page: Page, path: string): Promise<void> {
  await page.goto('/');
  await waitReady(page);
  await dropFile(page, path);
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'ended', null, { timeout: 60_000 });
  await expect(page.locator('#export-gltf')).toBeEnabled();
}

async function download(page: Page, button: string): Promise<{ name: string; bytes: ArrayBuffer }> {
  const [dl] = await Promise.all([page.waitForEvent('download', { timeout: 60_000 }), page.locator(button).click()]);
  const path = test.info().outputPath(dl.suggestedFilename());
  await dl.saveAs(path);
  const b = readFileSync(path);
  return { name: dl.suggestedFilename(), bytes: b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength) as ArrayBuffer };
}

test('the played animation downloads as a frames file and a glTF that three.js plays back the same', async ({ page }) => {
  await playToEnd(page, fixture('silence_then_speech.wav'));
  const h = await hook(page);
  expect(h.error).toBeNull();

  // Frames file: every model frame of the playback, with its ARKit weights.
  const frames = await download(page, '#export-frames');
  expect(frames.name).toBe('silence_then_speech.fpframes');
  const file = decodeFramesFile(frames.bytes);
  const count = h.framesReceived;
  expect(file.header).toMatchObject({ fps: manifest.fps, vertex_count: manifest.vertex_count, frame_count: count, model: manifest.name });
  const n = manifest.vertex_count * 3;
  const frame = (k: number) => file.vertices.subarray(k * n, (k + 1) * n);
  const weights = (k: number) => file.arkitWeights!.subarray(k * 52, (k + 1) * 52);
  // The very frames the face showed: their mouth opening is what the page measured per frame.
  const meter = new MouthMeter(template.restPositions, manifest.regions.lip);
  for (let k = 0; k < count; k++) expect(meter.opening(frame(k))).toBeCloseTo(h.frameOpenings[k], 9);

  // The ARKit weights reproduce the model's lip motion (bound chosen from measurements: docs/export.md).
  const solver = createArkitSolver(template);
  const errors: number[] = [], motion: number[] = [];
  let solvedDiff = 0;
  for (let k = 1; k < count; k++) {
    const r = arkitResidual(solver, frame(k), weights(k), manifest.regions.lip);
    errors.push(...r.errors);
    motion.push(...r.motion);
    if (k % 20 === 0) { // the browser's solve is the same computation as here
      const w = solveArkitWeights(solver, frame(k));
      for (let j = 0; j < 52; j++) solvedDiff = Math.max(solvedDiff, Math.abs(w[j] - weights(k)[j]));
    }
  }
  const speaking = errors.filter((_, i) => motion[i] > 0.5e-3);
  const e = median(errors), m = median(motion), es = median(speaking), ms = median(motion.filter((x) => x > 0.5e-3));
  console.log(`ARKit fit on ${count} played frames: median lip-vertex error ${(e * 1e3).toFixed(3)} mm (motion ${(m * 1e3).toFixed(3)} mm); ` +
    `where the lips move > 0.5 mm: ${(es * 1e3).toFixed(3)} mm of ${(ms * 1e3).toFixed(3)} mm (${(100 * es / ms).toFixed(1)} %); ` +
    `p95 ${(errors.sort((a, b) => a - b)[Math.floor(0.95 * errors.length)] * 1e3).toFixed(3)} mm; solve ${median(h.arkitMs).toFixed(2)} ms/frame (median, main thread)`);
  expect(es).toBeLessThan(0.3e-3);
  expect(es / ms).toBeLessThan(0.08);
  expect(solvedDiff).toBeLessThan(1e-4);

  // glTF: both meshes and both clips, the same frame count and the same motion after import.
  const glb = await download(page, '#export-gltf');
  expect(glb.name).toBe('silence_then_speech.glb');
  // The Khronos glTF validator (what Blender's and other importers expect of a file): no issues.
  const report = await validateBytes(new Uint8Array(glb.bytes), { maxIssues: 20 });
  expect(report.issues.messages).toEqual([]);
  expect(report.info).toMatchObject({ animationCount: 2, hasMorphTargets: true, hasTextures: true });
  // Node has no image decoder: textures load as placeholders, the PNG is checked by its header.
  const loader = new GLTFLoader().register(() => ({ name: 'placeholder_textures', loadTexture: () => Promise.resolve(new THREE.Texture()) }));
  const gltf = await loader.parseAsync(glb.bytes, '');
  // The template's texture comes along, decompressed from KTX2 to PNG (1024 × 1024).
  const images = gltf.parser.json.images as { mimeType: string; bufferView: number }[];
  expect(images.map((i) => i.mimeType)).toEqual(['image/png']);
  const png = new DataView(await gltf.parser.getDependency('bufferView', images[0].bufferView) as ArrayBuffer);
  expect([png.getUint32(0), png.getUint32(16), png.getUint32(20)]).toEqual([0x89504e47, 1024, 1024]);
  const arkit = gltf.scene.getObjectByName(GLTF_NODE_ARKIT) as THREE.Mesh;
  const verts = gltf.scene.getObjectByName(GLTF_NODE_VERTICES) as THREE.Mesh;
  expect(verts.morphTargetInfluences).toHaveLength(count);
  expect(arkit.morphTargetInfluences).toHaveLength(52);
  const clip = (name: string) => gltf.animations.find((a) => a.name === name)!;
  for (const name of [GLTF_CLIP_ARKIT, GLTF_CLIP_VERTICES]) {
    expect(clip(name).tracks[0].times).toHaveLength(count);
    expect(clip(name).duration).toBeCloseTo((count - 1) / manifest.fps, 4);
  }
  const mixer = new THREE.AnimationMixer(gltf.scene);
  for (const name of [GLTF_CLIP_ARKIT, GLTF_CLIP_VERTICES]) {
    const action = mixer.clipAction(clip(name)).setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    action.play();
  }
  const pose = (mesh: THREE.Mesh) => {
    const g = mesh.geometry;
    const out = Float32Array.from(g.getAttribute('position').array as Float32Array);
    mesh.morphTargetInfluences!.forEach((w, t) => {
      if (w === 0) return;
      const d = g.morphAttributes.position![t].array as Float32Array;
      for (let i = 0; i < out.length; i++) out[i] += w * d[i];
    });
    return out;
  };
  // Sampled 1e-4 s into a LINEAR key, a pose may have moved that share of the way to the next
  // frame's: the ARKit head's error is measured beyond that allowance (the vertex clip's keys
  // move far less in 1e-4 s than its 1e-6 bound, so it needs none).
  const into = 1e-4 * manifest.fps;
  let vertexError = 0, arkitError = 0;
  for (let k = 0; k < count; k += 7) {
    mixer.setTime(k / manifest.fps + 1e-4);
    const v = pose(verts);
    for (let i = 0; i < n; i++) vertexError = Math.max(vertexError, Math.abs(v[i] - frame(k)[i]));
    // The ARKit head, posed by three.js, is the template posed by the solved weights.
    const a = pose(arkit), expected = applyArkitWeights(solver, weights(k));
    const next = k + 1 < count ? applyArkitWeights(solver, weights(k + 1)) : expected;
    for (let i = 0; i < n; i++) arkitError = Math.max(arkitError, Math.abs(a[i] - expected[i]) - into * Math.abs(next[i] - expected[i]));
  }
  expect(vertexError).toBeLessThan(1e-6);
  expect(arkitError).toBeLessThan(2e-6);
});

test('the played animation records as a WebM with its sound, as long as the audio', async ({ page }) => {
  const path = fixture('speech_22k.wav');
  const audio = readPcm16(path);
  const seconds = audio.samples.length / audio.rate;
  await playToEnd(page, path);
  await expect(page.locator('#record-video')).toBeEnabled();
  const video = await download(page, '#record-video');
  expect(video.name).toBe('speech_22k.webm');
  const h = await hook(page);
  expect(h.error).toBeNull();
  expect(h.recording).toMatchObject({ mimeType: 'video/webm;codecs=vp8,opus', fallback: false });
  const file = test.info().outputPath(video.name);
  const probe = JSON.parse(execFileSync('ffprobe', ['-v', 'error', '-show_streams', '-show_format', '-show_entries', 'packet=stream_index,pts_time,duration_time', '-of', 'json', file], { encoding: 'utf8' }));
  const streams = probe.streams as { index: number; codec_type: string; codec_name: string }[];
  expect(streams.map((s) => `${s.codec_type}:${s.codec_name}`).sort()).toEqual(['audio:opus', 'video:vp8']);
  // The length in the header (MediaRecorder writes none; we add it) and where each stream's packets end.
  const end = (type: string) => {
    const index = streams.find((s) => s.codec_type === type)!.index;
    const packets = (probe.packets as { stream_index: number; pts_time: string; duration_time?: string }[]).filter((p) => p.stream_index === index);
    return Math.max(...packets.map((p) => Number(p.pts_time) + Number(p.duration_time ?? 0)));
  };
  const videoPackets = (probe.packets as { stream_index: number }[]).filter((p) => p.stream_index === streams.find((s) => s.codec_type === 'video')!.index).length;
  const header = Number(probe.format.duration);
  console.log(`WebM: header ${header.toFixed(3)} s, audio ${end('audio').toFixed(3)} s, video ${end('video').toFixed(3)} s (${videoPackets} frames), sound ${seconds.toFixed(3)} s, ${(video.bytes.byteLength / 1e6).toFixed(2)} MB`);
  // The header's duration is where the last packet starts: the streams' end less that packet's own
  // length (60 ms of Opus, or one video frame: a few per second with software WebGL).
  expect(Math.abs(header - Math.max(end('audio'), end('video')))).toBeLessThan(0.2);
  // The recorder is started 0.5 s before the sound and stopped 0.25 s after it (docs/export.md),
  // so that none of the sound is cut: the file is the sound plus 0.75 s of still face and silence,
  // and whatever the recorder takes to start and stop, which grows with the machine's load (0.35 s
  // on a quiet one, 1.75 s seen on a busy one). The bound catches a recording that runs on, not load.
  expect(end('audio') - seconds).toBeGreaterThan(0.1);
  expect(end('audio') - seconds).toBeLessThan(4.0);
  // Video frames arrive as fast as the face is drawn: a few per second with software WebGL here.
  expect(end('video') - seconds).toBeGreaterThan(0);
  expect(end('video') - seconds).toBeLessThan(4.0);
  expect(videoPackets).toBeGreaterThan(seconds * 2); // the face kept being drawn (software WebGL here)
});
