/**
 * The demo page: wires the model loader, the inference worker, audio sources and the face view
 * to the controls. Everything model-specific comes from models/<name>/manifest.json.
 */
import { decodeAudioFile } from './audio/decode';
import { FacePolicyError, toFacePolicyError } from './errors';
import { FaceRenderer } from './face/FaceRenderer';
import type { FaceTemplate } from './face/template';
import { MouthMeter } from './face/mouth';
import { InferenceClient } from './inference/client';
import { loadGoldenStream } from './model/golden';
import { loadModel, type LoadedModel } from './model/loader';
import { supportedSteps } from './model/manifest';
import { FileSession } from './stream/file-session';
import { MicSession } from './stream/mic-session';
import { LivePlot } from './ui/plot';
import { TestHook } from './ui/test-hook';
import { createArkitSolver, type ArkitSolver } from './face/arkit-solve';
import { AnimationRecord, MIC_RECORD_SECONDS } from './export/animation-record';
import { exportAnimationGltf, exportTemplateOf, MAX_VERTEX_ANIMATION_FRAMES } from './export/gltf-export';
import { encodeFramesFile } from './export/frames-file';
import { recordWebM } from './export/webm-recorder';
import { ReplaySession } from './export/replay';
import { baseName, downloadBlob } from './export/download';
import type { BackendInfo, BackendPreference } from '../workers/protocol';

const $ = <T extends HTMLElement>(id: string) => document.getElementById(id) as T;
const ui = {
  canvas: $<HTMLCanvasElement>('face'),
  overlay: $('load-overlay'),
  loadLabel: $('load-label'),
  progress: $<HTMLProgressElement>('load-progress'),
  badge: $('backend'),
  modelName: $('model-name'),
  message: $('message'),
  mic: $<HTMLButtonElement>('mic'),
  stop: $<HTMLButtonElement>('stop'),
  drop: $('drop'),
  file: $<HTMLInputElement>('file'),
  steps: $<HTMLInputElement>('steps'),
  stepsValue: $('steps-value'),
  latency: $('latency'),
  rtf: $('rtf'),
  source: $('source'),
  plot: $<HTMLCanvasElement>('plot'),
  exportGltf: $<HTMLButtonElement>('export-gltf'),
  exportFrames: $<HTMLButtonElement>('export-frames'),
  recordVideo: $<HTMLButtonElement>('record-video'),
};

const params = new URLSearchParams(location.search);
const modelName = params.get('model') ?? 'default';
const backendPref = (['auto', 'webgpu', 'wasm'].includes(params.get('backend') ?? '') ? params.get('backend') : 'auto') as BackendPreference;
const threads = Number(params.get('threads') ?? 0) || 0;

const hook = new TestHook();
(window as unknown as { __facepolicy: TestHook }).__facepolicy = hook;

const renderer = new FaceRenderer(ui.canvas);
const plot = new LivePlot(ui.plot, 240, ' mm');
let model: LoadedModel | undefined;
let client: InferenceClient | undefined;
let rest: Float32Array | undefined;
let meter: MouthMeter | undefined;
let session: FileSession | MicSession | ReplaySession | undefined;
let faceTemplate: FaceTemplate | undefined;
/** Solves each frame's ARKit weights; undefined for a template without ARKit targets. */
let solver: ArkitSolver | undefined;
/** The frames of the last playback, for export. */
let lastAnimation: AnimationRecord | undefined;

/** The stream driving the face; the renderer draws every display frame only while there is one. */
function setSession(s: FileSession | MicSession | ReplaySession | undefined): void {
  session = s;
  renderer.animating = s !== undefined;
}

function showMessage(kind: 'error' | 'info', text: string, code = ''): void {
  ui.message.hidden = false;
  ui.message.dataset.kind = kind;
  ui.message.dataset.code = code;
  ui.message.textContent = text;
}

function clearMessage(): void {
  ui.message.hidden = true;
  ui.message.textContent = '';
  ui.message.dataset.code = '';
}

function showError(e: unknown, fallback: Parameters<typeof toFacePolicyError>[1], context: string): void {
  const err = toFacePolicyError(e, fallback, context);
  console.error(err);
  hook.error = { code: err.code, message: err.message };
  showMessage('error', err.message, err.code);
}

function showBackend(info: BackendInfo): void {
  hook.backend = info;
  ui.badge.dataset.backend = info.backend;
  ui.badge.textContent = info.backend === 'webgpu'
    ? 'WebGPU'
    : `WASM · ${info.threads} thread${info.threads === 1 ? '' : 's'}${crossOriginIsolated ? '' : ' (not isolated)'}`;
  ui.badge.title = [info.adapter, info.fallbackReason && `WebGPU not used: ${info.fallbackReason}`].filter(Boolean).join('\n') || 'Inference backend';
}

async function boot(): Promise<void> {
  if (!/^[\w.-]+$/.test(modelName)) throw new FacePolicyError('model-load-failed', `"${modelName}" is not a model folder name`);
  renderer.start();
  const t0 = performance.now();
  const base = `${import.meta.env.BASE_URL}models/${modelName}/`;
  ui.loadLabel.textContent = `Loading model "${modelName}"…`;
  model = await loadModel(base, (p) => {
    ui.progress.max = Math.max(1, p.total);
    ui.progress.value = p.loaded;
    ui.loadLabel.textContent = `Loading model "${modelName}": ${(p.loaded / 1e6).toFixed(1)} of ${(p.total / 1e6).toFixed(1)} MB`;
  });
  const tFetched = performance.now();
  const m = model.manifest;
  ui.modelName.textContent = `${m.name}${m.trained ? '' : ' (untrained)'} · ${m.fps} fps · ${m.sample_rate / 1000} kHz`;
  const template = await renderer.load(model.template, base + m.template.file, { drivenMesh: m.template.mesh });
  if (template.vertexCount !== m.vertex_count) {
    throw new FacePolicyError('template-invalid', `${m.template.file} has ${template.vertexCount} vertices in "${m.template.mesh}", the manifest expects ${m.vertex_count}. Re-export the model.`);
  }
  rest = template.restPositions;
  faceTemplate = template;
  try {
    solver = createArkitSolver(template);
  } catch (e) {
    // Still a working face: exports then carry the vertex animation only.
    console.warn((e as Error).message);
  }
  const tTemplate = performance.now();
  meter = new MouthMeter(rest, m.regions.lip);
  ui.loadLabel.textContent = 'Starting inference…';
  ui.progress.removeAttribute('value');
  client = await InferenceClient.create(model, rest, { backend: backendPref, threads });
  client.events = {
    frames: (e) => {
      if (!session || session instanceof ReplaySession || session.streamId !== e.stream) return;
      const size = rest!.length;
      for (let k = 0; k < e.vertices.length / size && e.first + k < 1e6; k++) {
        hook.frameOpenings[e.first + k] = meter!.opening(e.vertices.subarray(k * size, (k + 1) * size));
      }
      session.onFrames(e);
      recordFrames(e.first, e.vertices);
      hook.framesReceived = e.first + e.vertices.length / size;
      hook.steps.push({ ms: e.stepMs, rtf: e.realTimeFactor });
      ui.latency.textContent = `${e.stepMs.toFixed(0)} ms`;
      ui.rtf.textContent = e.realTimeFactor.toFixed(2);
    },
    done: (e) => {
      if (session instanceof FileSession && session.streamId === e.stream) session.onDone();
      if (e.clampedActions > 0) console.warn(`${e.clampedActions} actions were outside the inverse's domain`);
    },
    backend: (info) => {
      showBackend(info);
      showMessage('info', `WebGPU stopped working (${info.fallbackReason}); continuing on WASM.`, 'webgpu-lost');
    },
    error: (e) => {
      showError(e, 'inference-failed', 'Inference failed');
      if (session?.streamId === e.stream) void stopSession();
    },
  };
  showBackend(client.info!);
  hook.loadMs = { fetchAndVerify: tFetched - t0, template: tTemplate - tFetched, backend: performance.now() - tTemplate };
  const steps = supportedSteps(m);
  ui.steps.min = String(steps[0]);
  ui.steps.max = String(steps[steps.length - 1]);
  ui.steps.value = String(m.scheduler.default_steps);
  ui.stepsValue.textContent = ui.steps.value;
  ui.overlay.hidden = true;
  ui.mic.disabled = false;
  const pose = params.get('pose');
  if (pose) showPose(template, pose);
  hook.ready = true;
  hook.vertexCount = m.vertex_count;
  hook.fps = m.fps;
  hook.selfTest = async () => client!.selfTest(await loadGoldenStream(model!));
  hook.loseGpuDevice = () => client!.loseGpuDevice();
}

/**
 * ?pose=jawOpen:1,mouthSmile_L:0.5 shows the template deformed by its own morph targets, through
 * the same vertex path the model drives: a check of a template (and of the renderer) without audio.
 */
function showPose(template: FaceTemplate, spec: string): void {
  const v = template.restPositions.slice();
  for (const part of spec.split(',')) {
    const [name, w = '1'] = part.split(':');
    const d = template.targets.get(name);
    if (!d) {
      showMessage('error', `The template has no morph target "${name}" (it has ${[...template.targets.keys()].join(', ') || 'none'}).`, 'template-invalid');
      return;
    }
    for (let i = 0; i < v.length; i++) v[i] += Number(w) * d[i];
  }
  renderer.setVertices(v);
  hook.onDisplayed(v);
  hook.mouthOpening = meter!.opening(v);
  showMessage('info', `Showing the template's pose ${spec}.`, 'pose');
}

renderer.onBeforeRender = () => {
  if (!session || !meter) return;
  const v = session.sample();
  renderer.setVertices(v);
  plot.draw();
  hook.onDisplayed(v);
};

// The face's mouth opening at 30 Hz on the session's clock, whatever the display rate (software
// rendering in headless test browsers can drop to a few frames a second).
setInterval(() => {
  if (!session || !meter) return;
  const opening = meter.opening(session.sample());
  plot.push(opening * 1000); // 240 samples: the last 8 s
  hook.onSampled(session instanceof FileSession ? session.playbackTime : performance.now() / 1000, opening);
}, 1000 / 30);

/** A new playback replaces the animation the export buttons act on. */
function startRecord(record: AnimationRecord): void {
  lastAnimation = record;
  ui.exportGltf.disabled = ui.exportFrames.disabled = ui.recordVideo.disabled = true;
}

/** Keeps the frames for export and solves their ARKit weights as they arrive (main thread). */
function recordFrames(first: number, vertices: Float32Array): void {
  if (!lastAnimation) return;
  try {
    lastAnimation.push(first, vertices);
  } catch (e) {
    // Export is a side job: a gap in the record must not stop the face.
    console.warn(`Export disabled for this playback: ${(e as Error).message}`);
    lastAnimation = undefined;
    ui.exportGltf.disabled = ui.exportFrames.disabled = ui.recordVideo.disabled = true;
    return;
  }
  if (solver) {
    const before = lastAnimation.solvedCount, t0 = performance.now();
    const solved = lastAnimation.weights(solver).length;
    if (solved > before) hook.arkitMs.push((performance.now() - t0) / (solved - before));
  }
  hook.animationFrames = lastAnimation.frameCount;
  const ready = lastAnimation.frameCount > 1;
  ui.exportGltf.disabled = ui.exportFrames.disabled = !ready;
  ui.recordVideo.disabled = !ready || !lastAnimation.audio;
}

async function downloadGltf(): Promise<void> {
  const record = lastAnimation;
  if (!record || !faceTemplate || !model) return;
  clearMessage();
  try {
    const frames = record.allFrames();
    const long = frames.length > MAX_VERTEX_ANIMATION_FRAMES;
    const weights = solver ? record.weights(solver) : undefined;
    if (long && !weights) throw new FacePolicyError('export-failed', `The animation is longer than the ${MAX_VERTEX_ANIMATION_FRAMES / record.fps} s a glTF vertex animation holds, and the template has no ARKit targets. Download the frames file instead.`);
    // Decompresses the template's KTX2 texture (on a WebGL context of its own) so it can go in the file.
    const textureUtils = await import('three/examples/jsm/utils/WebGLTextureUtils.js');
    const glb = await exportAnimationGltf({
      template: exportTemplateOf(faceTemplate), frames, fps: record.fps, weights, names: solver?.names, vertexAnimation: !long, textureUtils,
    });
    downloadBlob(new Blob([glb], { type: 'model/gltf-binary' }), `${baseName(record.source)}.glb`);
    if (long) showMessage('info', `The glTF holds the ARKit animation only: its vertex animation is limited to ${MAX_VERTEX_ANIMATION_FRAMES / record.fps} s (one morph target per frame). The frames file has every frame.`, 'export-long');
    else if (record.truncated) showMessage('info', `Only the first ${record.duration.toFixed(0)} s were kept for export.`, 'export-truncated');
  } catch (e) {
    showError(e, 'export-failed', 'The glTF could not be exported');
  }
}

function downloadFrames(): void {
  const record = lastAnimation;
  if (!record || !model) return;
  clearMessage();
  try {
    const blob = encodeFramesFile({ fps: record.fps, frames: record.allFrames(), weights: solver && record.weights(solver), names: solver?.names, model: model.manifest.name });
    downloadBlob(blob, `${baseName(record.source)}.fpframes`);
    if (record.truncated) showMessage('info', `Only the first ${record.duration.toFixed(0)} s were kept for export.`, 'export-truncated');
  } catch (e) {
    showError(e, 'export-failed', 'The frames file could not be written');
  }
}

/** Plays the last animation again with its sound (no inference) and records the canvas. */
async function recordVideo(): Promise<void> {
  const record = lastAnimation;
  if (!record) return;
  await stopSession();
  clearMessage();
  let replay: ReplaySession | undefined;
  try {
    replay = new ReplaySession(record);
    setSession(replay);
    hook.state = 'recording';
    hook.recording = null;
    ui.stop.disabled = false;
    ui.recordVideo.disabled = true;
    ui.recordVideo.textContent = 'Recording…';
    const r = await recordWebM({
      canvas: ui.canvas, audioContext: replay.context, source: replay.output, durationSec: replay.duration,
      startSound: () => replay!.start(0.05),
    });
    if (session !== replay) {
      showMessage('info', 'The recording was stopped; nothing was saved.', 'recording-stopped');
      return;
    }
    hook.recording = { mimeType: r.mimeType, fallback: r.fallback, bytes: r.blob.size };
    downloadBlob(r.blob, `${baseName(record.source)}.webm`);
    if (r.fallback) showMessage('info', `Recorded as ${r.mimeType}: this browser does not record VP8/Opus WebM.`, 'recording-fallback');
  } catch (e) {
    showError(e, 'recording-unsupported', 'The video could not be recorded');
  } finally {
    ui.recordVideo.textContent = 'Record video';
    ui.recordVideo.disabled = !lastAnimation?.audio;
    if (replay && session === replay) {
      await stopSession();
      hook.state = 'ended';
    }
  }
}

async function stopSession(): Promise<void> {
  const s = session;
  setSession(undefined);
  ui.stop.disabled = true;
  ui.mic.textContent = 'Start microphone';
  ui.mic.classList.remove('active');
  hook.state = 'idle';
  if (s) await s.stop();
  if (rest) renderer.setVertices(rest);
}

async function playFile(file: File): Promise<void> {
  if (!client || !model) return;
  await stopSession();
  clearMessage();
  ui.source.textContent = `${file.name} (decoding…)`;
  try {
    const bytes = await file.arrayBuffer();
    const decoder = new OfflineAudioContext(1, 1, 48000);
    const audio = await decodeAudioFile(bytes, file.name, decoder);
    ui.source.textContent = `${file.name} · ${audio.description} · ${(audio.channels[0].length / audio.sampleRate).toFixed(1)} s`;
    hook.reset();
    hook.decoded = {
      description: audio.description,
      seconds: audio.channels[0].length / audio.sampleRate,
      peak: audio.channels.reduce((m, ch) => ch.reduce((a, v) => Math.max(a, Math.abs(v)), m), 0),
    };
    hook.state = 'buffering';
    startRecord(new AnimationRecord({ fps: model.manifest.fps, rest: rest!, audio, source: file.name }));
    const s = new FileSession(audio, client, model.manifest, rest!, {
      ddimSteps: Number(ui.steps.value),
      onStatus: (st) => { hook.state = st.state; hook.stalls = st.stalls; hook.audioSent = st.sent; hook.playbackTime = st.time; },
      onEnded: () => { if (session === s) { setSession(undefined); ui.stop.disabled = true; hook.state = 'ended'; renderer.setVertices(rest!); } },
    });
    setSession(s);
    ui.stop.disabled = false;
  } catch (e) {
    ui.source.textContent = file.name;
    showError(e, 'audio-corrupt', `${file.name} could not be played`);
  }
}

async function toggleMic(): Promise<void> {
  if (!client || !model) return;
  if (session instanceof MicSession) return stopSession();
  await stopSession();
  clearMessage();
  ui.mic.disabled = true;
  try {
    hook.reset();
    startRecord(new AnimationRecord({ fps: model.manifest.fps, rest: rest!, source: 'microphone', maxSeconds: MIC_RECORD_SECONDS }));
    const s = await MicSession.start(client, model.manifest, rest!, Number(ui.steps.value), (st) => {
      ui.source.textContent = `${s.deviceLabel} · face ${Math.round(st.latency * 1000)} ms behind`;
      hook.micLatency = st.latency;
    });
    setSession(s);
    hook.state = 'mic';
    ui.mic.textContent = 'Stop microphone';
    ui.mic.classList.add('active');
    ui.stop.disabled = false;
    ui.source.textContent = s.deviceLabel;
  } catch (e) {
    showError(e, 'mic-failed', 'The microphone could not be started');
  } finally {
    ui.mic.disabled = false;
  }
}

ui.mic.addEventListener('click', () => void toggleMic());
ui.stop.addEventListener('click', () => void stopSession());
ui.exportGltf.addEventListener('click', () => void downloadGltf());
ui.exportFrames.addEventListener('click', () => downloadFrames());
ui.recordVideo.addEventListener('click', () => void recordVideo());
ui.steps.addEventListener('input', () => {
  ui.stepsValue.textContent = ui.steps.value;
  client?.setDdimSteps(Number(ui.steps.value));
});
ui.file.addEventListener('change', () => {
  const f = ui.file.files?.[0];
  if (f) void playFile(f);
  ui.file.value = '';
});
ui.drop.addEventListener('keydown', (e) => { if (e.key === 'Enter' || e.key === ' ') ui.file.click(); });
for (const type of ['dragenter', 'dragover'] as const) {
  ui.drop.addEventListener(type, (e) => { e.preventDefault(); ui.drop.classList.add('over'); });
}
ui.drop.addEventListener('dragleave', () => ui.drop.classList.remove('over'));
ui.drop.addEventListener('drop', (e) => {
  e.preventDefault();
  ui.drop.classList.remove('over');
  const f = e.dataTransfer?.files?.[0];
  if (f) void playFile(f);
});
// A file dropped anywhere else must not make the browser navigate away from the demo.
window.addEventListener('dragover', (e) => e.preventDefault());
window.addEventListener('drop', (e) => e.preventDefault());

boot().catch((e) => {
  ui.loadLabel.textContent = 'The model could not be loaded.';
  ui.progress.hidden = true;
  ui.badge.textContent = 'no model';
  showError(e, 'model-load-failed', 'The model could not be loaded');
});
