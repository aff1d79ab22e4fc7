/**
 * The demo page: the controls, the plot, the stats and the test hook, wired to one FacePlayer
 * (src/player/), the same runtime the <face-policy> element and createFace use.
 */
import type { FacePolicyErrorCode } from '../core/errors';
import { articulationGainProblem } from '../core/manifest';
import type { BackendPreference } from '../core/protocol';
import { MAX_VERTEX_ANIMATION_FRAMES } from '../export/gltf-export';
import { MouthMeter } from '../face/mouth';
import { FacePlayer } from '../player/face-player';
import { baseName, downloadBlob } from './download';
import { LivePlot } from './plot';
import { TestHook } from './test-hook';
// The URL of the WASM build's binary that the inference worker's onnxruntime fetches (the same asset).
import ortWasmUrl from 'onnxruntime-web/ort-wasm-simd-threaded.wasm?url';

const $ = <T extends HTMLElement>(id: string) => document.getElementById(id) as T;
const ui = {
  canvas: $<HTMLCanvasElement>('face'), overlay: $('load-overlay'), loadLabel: $('load-label'), progress: $<HTMLProgressElement>('load-progress'),
  badge: $('backend'), modelName: $('model-name'), message: $('message'), mic: $<HTMLButtonElement>('mic'), stop: $<HTMLButtonElement>('stop'),
  drop: $('drop'), file: $<HTMLInputElement>('file'), steps: $<HTMLInputElement>('steps'), stepsValue: $('steps-value'),
  latency: $('latency'), rtf: $('rtf'), source: $('source'), plot: $<HTMLCanvasElement>('plot'),
  exportGltf: $<HTMLButtonElement>('export-gltf'), exportFrames: $<HTMLButtonElement>('export-frames'), recordVideo: $<HTMLButtonElement>('record-video'),
};

const params = new URLSearchParams(location.search);
const modelName = params.get('model') ?? 'default';
const backend = (['auto', 'webgpu', 'wasm'].includes(params.get('backend') ?? '') ? params.get('backend') : 'auto') as BackendPreference;
const hook = new TestHook();
(window as unknown as { __facepolicy: TestHook }).__facepolicy = hook;
const plot = new LivePlot(ui.plot, 240, ' mm');
// ?articulation-gain=1: the loop's frames without the model's gain, to compare (any 0 < G <= 4 is accepted).
const gainParam = params.get('articulation-gain');
const gainProblem = gainParam === null ? undefined : articulationGainProblem(gainParam.trim() === '' ? NaN : Number(gainParam));
// The app build bundles onnxruntime-web with its worker; the KTX2 transcoder is served at /vendor/basis/.
const player = new FacePlayer(ui.canvas, {
  backend, threads: Number(params.get('threads') ?? 0) || 0, workerHangMs: Number(params.get('workerHangMs') ?? 0) || undefined, assetsBase: `${import.meta.env.BASE_URL}vendor/`, bundledOrt: true,
  closureGuidance: params.get('closure-guidance') !== 'off', // ?closure-guidance=off: the model's plain frames, to compare
  articulationGain: gainParam === null || gainProblem ? undefined : Number(gainParam),
});
let meter: MouthMeter | undefined;
/** Counts this page's play requests: only the latest one updates the page. */
let request = 0;
let recordingStopped = false;

function showMessage(kind: 'error' | 'info', text: string, code = ''): void {
  Object.assign(ui.message, { hidden: !text, textContent: text });
  Object.assign(ui.message.dataset, { kind, code });
}
const clearMessage = () => showMessage('info', '');
function showError(code: FacePolicyErrorCode, message: string): void {
  console.error(`${code}: ${message}`);
  hook.error = { code, message };
  showMessage('error', message, code);
}
if (gainProblem) showError('inference-failed', `?articulation-gain=${gainParam}: ${gainProblem}; the model's own gain plays.`);
const setExportButtons = (enabled: boolean, video = enabled) => {
  ui.exportGltf.disabled = ui.exportFrames.disabled = !enabled;
  ui.recordVideo.disabled = !video;
};

const mb = (n: number) => (n / 1e6).toFixed(1);
/** Where the model files came from, in words (the load label, then the badge's tooltip). */
function filesFrom(): string {
  const { total, fromCache } = hook.modelBytes, c = hook.cache;
  if (!c) return '';
  if (!c.available) return `downloaded, not cached: ${c.reason}`;
  const refused = c.rejected.length ? `; cached ${c.rejected.join(', ')} failed its hash check and was downloaded again` : '';
  if (fromCache >= total && total > 0) return `from this browser's cache, hash-checked${refused}`;
  return fromCache > 0 ? `${mb(fromCache)} MB from this browser's cache, the rest downloaded${refused}` : `downloaded, kept in this browser's cache for the next visit${refused}`;
}
player.addEventListener('progress', ({ detail: p }) => {
  ui.progress.max = Math.max(1, p.total);
  ui.progress.value = p.loaded;
  hook.modelBytes = { total: p.total, fromCache: p.fromCache ?? 0 };
  hook.cache = p.cache ?? null;
  ui.loadLabel.textContent = `Loading model "${modelName}": ${mb(p.loaded)} of ${mb(p.total)} MB${hook.cache ? ` (${filesFrom()})` : ''}`;
});
player.addEventListener('error', ({ detail: e }) => { if (!recordingStopped) showError(e.code, e.message); });
player.addEventListener('backend', ({ detail: info }) => {
  hook.backend = info;
  ui.badge.dataset.backend = info.backend;
  ui.badge.textContent = info.backend === 'webgpu'
    ? 'WebGPU'
    : `WASM · ${info.threads} thread${info.threads === 1 ? '' : 's'}${crossOriginIsolated ? '' : ' (not isolated)'}`;
  ui.badge.title = [info.adapter, info.fallbackReason && `WebGPU not used: ${info.fallbackReason}`, hook.cache && `Model files: ${filesFrom()}`].filter(Boolean).join('\n') || 'Inference backend';
  if (hook.ready) showMessage('info', `WebGPU stopped working (${info.fallbackReason}); continuing on WASM.`, 'webgpu-lost');
});
player.addEventListener('ready', ({ detail }) => {
  const m = player.manifest!, template = player.template!;
  ui.modelName.textContent = `${m.name}${m.trained ? '' : ' (untrained)'} · ${m.fps} fps · ${m.sample_rate / 1000} kHz`;
  meter = new MouthMeter(template.restPositions, m.regions.lip);
  try {
    player.setArkit(true); // every frame's ARKit weights, for export
  } catch (e) {
    console.warn((e as Error).message); // still a working face: exports carry the vertex animation only
  }
  const steps = player.ddimStepCounts;
  Object.assign(ui.steps, { min: String(steps[0]), max: String(steps[steps.length - 1]), value: String(player.ddimSteps) });
  ui.stepsValue.textContent = ui.steps.value;
  ui.overlay.hidden = true;
  const pose = params.get('pose');
  if (pose) showPose(pose);
  Object.assign(hook, { ready: true, vertexCount: detail.vertexCount, fps: detail.fps, loadMs: player.loadMs ?? null });
  hook.selfTest = () => player.selfTest();
  hook.loseGpuDevice = () => player.loseGpuDevice();
  hook.crashWorker = (how) => player.crashWorker(how);
});
player.addEventListener('step', ({ detail: e }) => {
  hook.framesReceived = e.first + e.frames;
  hook.steps.push({ ms: e.stepMs, rtf: e.realTimeFactor });
  ui.latency.textContent = `${e.stepMs.toFixed(0)} ms`;
  ui.rtf.textContent = e.realTimeFactor.toFixed(2);
  const frames = player.recorded?.frameCount ?? 0;
  hook.animationFrames = frames;
  setExportButtons(frames > 1, frames > 1 && !!player.recorded?.audio);
});
player.addEventListener('frame', ({ detail: f }) => {
  if (f.index < 1e6) hook.frameOpenings[f.index] = meter!.opening(f.vertices);
  hook.arkitMs = player.arkitMs;
});
player.addEventListener('status', ({ detail: st }) => {
  if (st.source === 'mic') {
    const ms = (s: number) => Math.round(s * 1000);
    ui.source.textContent = `${st.device} · face ${ms(st.latency)} ms behind`;
    ui.source.title = `look-ahead ${ms(st.lookahead)} ms + capture ${ms(st.captureBuffer)} ms + compute ${ms(Math.max(0, st.latency - st.lookahead - st.captureBuffer))} ms`;
    hook.micLatency = st.latency;
    return;
  }
  if (st.state === 'buffering' || st.state === 'playing') hook.state = st.state;
  Object.assign(hook, { stalls: st.stalls, audioSent: st.sent, playbackTime: st.time });
});
player.addEventListener('end', ({ detail }) => {
  hook.state = detail.reason === 'ended' ? 'ended' : 'idle';
  ui.stop.disabled = true;
  ui.mic.textContent = 'Start microphone';
  ui.mic.classList.remove('active');
});
player.onDraw = (v) => {
  plot.draw();
  hook.onDisplayed(v);
};
// The face's mouth opening at 30 Hz on the player's clock, whatever the display rate (software
// rendering in headless test browsers can drop to a few frames a second).
setInterval(() => {
  const now = player.now();
  if (!now || !meter) return;
  const opening = meter.opening(now.vertices);
  plot.push(opening * 1000); // 240 samples: the last 8 s
  hook.onSampled(now.time, opening);
}, 1000 / 30);

/** ?pose=jawOpen:1,mouthSmile_L:0.5: the template deformed by its own morph targets, through the model's vertex path. */
function showPose(spec: string): void {
  const template = player.template!;
  const v = template.restPositions.slice();
  for (const [name, w = '1'] of spec.split(',').map((part) => part.split(':'))) {
    const d = template.targets.get(name);
    if (!d) return showMessage('error', `The template has no morph target "${name}" (it has ${[...template.targets.keys()].join(', ') || 'none'}).`, 'template-invalid');
    for (let i = 0; i < v.length; i++) v[i] += Number(w) * d[i];
  }
  player.renderer.setVertices(v);
  hook.onDisplayed(v);
  hook.mouthOpening = meter!.opening(v);
  showMessage('info', `Showing the template's pose ${spec}.`, 'pose');
}

/** Starts a source (a file or the microphone); false when a later request took over or it failed (shown as `error`). */
async function begin(start: () => Promise<void>): Promise<boolean> {
  const mine = ++request;
  clearMessage();
  try {
    await start();
  } catch {
    return false;
  }
  if (mine !== request) return false;
  hook.reset();
  setExportButtons(false);
  ui.stop.disabled = false;
  return true;
}

async function playFile(file: File): Promise<void> {
  // The player waits for the model: a file dropped while it loads plays once it is ready.
  ui.source.textContent = hook.ready ? `${file.name} (decoding…)` : `${file.name} · plays once the model has loaded`;
  const mine = request + 1;
  if (!(await begin(() => player.playFile(file)))) {
    if (mine === request) ui.source.textContent = file.name;
    return;
  }
  const audio = player.recorded!.audio!, seconds = audio.channels[0].length / audio.sampleRate;
  ui.source.textContent = `${file.name} · ${audio.description} · ${seconds.toFixed(1)} s`;
  const peak = audio.channels.reduce((m, ch) => ch.reduce((a, v) => Math.max(a, Math.abs(v)), m), 0);
  Object.assign(hook, { decoded: { description: audio.description, seconds, peak }, state: 'buffering' });
}

async function toggleMic(): Promise<void> {
  if (player.playing === 'mic') return player.stop();
  ui.mic.disabled = true;
  if (!hook.ready) ui.source.textContent = 'Microphone · starts once the model has loaded';
  if (await begin(() => player.startMic())) {
    hook.state = 'mic';
    ui.mic.textContent = 'Stop microphone';
    ui.mic.classList.add('active');
  }
  ui.mic.disabled = false;
}

/** Runs an export and downloads what it makes, named after what was played. */
async function download(make: () => Blob | Promise<Blob>, extension: string, notes = (): [boolean, string, string][] => []): Promise<void> {
  const record = player.recorded;
  if (!record) return;
  clearMessage();
  let blob: Blob;
  try {
    blob = await make();
  } catch {
    return; // shown as `error`
  }
  downloadBlob(blob, `${baseName(record.source)}.${extension}`);
  const note = [...notes(), [record.truncated, `Only the first ${record.duration.toFixed(0)} s were kept for export.`, 'export-truncated']].find(([on]) => on);
  if (note) showMessage('info', note[1] as string, note[2] as string);
}

function downloadGltf(): Promise<void> {
  const record = player.recorded!, arkit = player.arkitNames.length > 0;
  const long = record.frameCount > MAX_VERTEX_ANIMATION_FRAMES, limit = MAX_VERTEX_ANIMATION_FRAMES / record.fps;
  if (long && !arkit) {
    return Promise.resolve(showError('export-failed', `The animation is longer than the ${limit} s a glTF vertex animation holds, and the template has no ARKit targets. Download the frames file instead.`));
  }
  return download(async () => player.exportGltf({
    vertexAnimation: !long, arkit,
    // Decompresses the template's KTX2 texture (on a WebGL context of its own) so it can go in the file.
    textureUtils: await import('three/examples/jsm/utils/WebGLTextureUtils.js'),
  }), 'glb', () => [[long, `The glTF holds the ARKit animation only: its vertex animation is limited to ${limit} s (one morph target per frame). The frames file has every frame.`, 'export-long']]);
}

/** Plays the last animation again with its sound (no inference) and records the canvas. */
async function recordVideo(): Promise<void> {
  player.stop();
  recordingStopped = false;
  Object.assign(hook, { state: 'recording', recording: null });
  ui.stop.disabled = false;
  ui.recordVideo.disabled = true;
  ui.recordVideo.textContent = 'Recording…';
  await download(async () => {
    const r = await player.recordWebM();
    hook.recording = { mimeType: r.mimeType, fallback: r.fallback, bytes: r.blob.size };
    return r.blob;
  }, 'webm', () => [[hook.recording?.fallback ?? false, `Recorded as ${hook.recording?.mimeType}: this browser does not record VP8/Opus WebM.`, 'recording-fallback']]);
  if (recordingStopped) showMessage('info', 'The recording was stopped; nothing was saved.', 'recording-stopped');
  recordingStopped = false;
  ui.recordVideo.textContent = 'Record video';
  ui.recordVideo.disabled = !player.recorded?.audio;
  if (hook.state === 'recording') hook.state = 'ended';
  ui.stop.disabled = true;
}

ui.mic.addEventListener('click', () => void toggleMic());
ui.stop.addEventListener('click', () => {
  if (hook.state === 'recording') {
    hook.state = 'idle';
    recordingStopped = true;
  }
  player.stop();
});
ui.exportGltf.addEventListener('click', () => void downloadGltf());
ui.exportFrames.addEventListener('click', () => void download(() => player.exportFrames({ arkit: player.arkitNames.length > 0 }), 'fpframes'));
ui.recordVideo.addEventListener('click', () => void recordVideo());
ui.steps.addEventListener('input', () => {
  ui.stepsValue.textContent = ui.steps.value;
  try {
    player.setDdimSteps(Number(ui.steps.value));
  } catch (e) {
    showError('inference-failed', (e as Error).message);
  }
});
ui.file.addEventListener('change', () => {
  const f = ui.file.files?.[0];
  if (f) void playFile(f);
  ui.file.value = '';
});
ui.drop.addEventListener('keydown', (e) => { if (e.key === 'Enter' || e.key === ' ') ui.file.click(); });
for (const type of ['dragenter', 'dragover'] as const) ui.drop.addEventListener(type, (e) => { e.preventDefault(); ui.drop.classList.add('over'); });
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

/**
 * The worker asks for onnxruntime's wasm (15 MB) only once the model files are in and the
 * template parsed; fetched now, beside the model files, it is in the HTTP cache when it asks.
 * Only where the WASM build will run: a WebGPU adapter means the WebGPU build's own binary.
 */
async function prefetchOrtWasm(): Promise<void> {
  if (backend !== 'wasm' && (await navigator.gpu?.requestAdapter().catch(() => null))) return;
  const res = await fetch(ortWasmUrl);
  await res.arrayBuffer(); // read to the end, or the cache entry is not complete
}
void prefetchOrtWasm().catch(() => {}); // only a head start: the worker fetches it anyway

ui.loadLabel.textContent = `Loading model "${modelName}"…`;
(/^[\w.-]+$/.test(modelName)
  ? player.load(`${import.meta.env.BASE_URL}models/${modelName}/`)
  : Promise.reject(showError('model-load-failed', `"${modelName}" is not a model folder name`))
).catch(() => {
  ui.loadLabel.textContent = 'The model could not be loaded.';
  ui.progress.hidden = true;
  ui.mic.disabled = true;
  ui.badge.textContent = 'no model';
});
