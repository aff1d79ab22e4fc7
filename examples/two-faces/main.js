// The whole embedding: import, define the element, put <face-policy> in the page (index.html).
// Everything below is this page's own controls.
import { defineFacePolicyElement, ArkitAvatar } from '../../dist-lib/facepolicy.js';

defineFacePolicyElement();

const faces = { a: document.getElementById('a'), b: document.getElementById('b') };
const log = document.getElementById('log');
const say = (text) => { log.textContent = text; };

for (const [id, face] of Object.entries(faces)) {
  face.addEventListener('ready', (e) => say(`face ${id}: ready on ${e.detail.backend.backend} (${e.detail.backend.threads} thread(s))`));
  face.addEventListener('error', (e) => say(`face ${id}: ${e.detail.message}`));
  face.addEventListener('end', (e) => say(`face ${id}: ${e.detail.reason} after ${e.detail.frames} frames`));
  // ?a=speech.wav&b=other.wav plays those files as soon as the faces are ready.
  const src = new URLSearchParams(location.search).get(id);
  if (src) { face.setAttribute('src', src); face.setAttribute('autoplay', ''); }
}

document.querySelectorAll('input[data-face]').forEach((input) => input.addEventListener('change', () => {
  const file = input.files?.[0];
  if (file) faces[input.dataset.face].playFile(file).catch(() => {}); // failures arrive as `error` events
  input.value = '';
}));
document.querySelectorAll('[data-mic]').forEach((b) => b.addEventListener('click', () => faces[b.dataset.mic].startMic().catch(() => {})));
document.querySelectorAll('[data-stop]').forEach((b) => b.addEventListener('click', () => faces[b.dataset.stop].stop()));

function download(blob, name) {
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = name;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 10_000);
}
document.getElementById('gltf').addEventListener('click', async () => {
  try { download(await faces.b.exportGltf(), 'face-b.glb'); } catch (e) { say(e.message); }
});
document.getElementById('frames').addEventListener('click', () => {
  try { download(faces.b.exportFrames(), 'face-b.fpframes'); } catch (e) { say(e.message); }
});

document.getElementById('video').addEventListener('click', async () => {
  try { download((await faces.b.recordWebM()).blob, 'face-b.webm'); } catch (e) { say(e.message); }
});

// The second head: any glTF with ARKit-named morph targets; here the template itself.
const jaw = document.getElementById('jaw');
// textures: 'plain' because this page's CSP has no 'unsafe-eval' (docs/embedding.md).
const avatar = await ArkitAvatar.load(document.getElementById('avatar'), '../../models/default/template.glb', { textures: 'plain' });
faces.b.addEventListener('frame', (e) => {
  if (!e.detail.arkitWeights) return;
  avatar.setWeights(e.detail.arkitWeights);
  jaw.textContent = `jawOpen ${avatar.weight('jawOpen').toFixed(2)}`;
});
faces.b.addEventListener('end', () => avatar.setWeights(new Float32Array(52)));

// For the console (and the browser tests): faces.a.stop(), faces.b.player.backend, ...
Object.assign(window, { faces, avatar });
