// `three` and `facepolicy` are the import map's names (index.html): the library gets the page's
// three.js, so the page has one copy of it.
import * as THREE from 'three';
import { defineFacePolicyElement } from 'facepolicy';

defineFacePolicyElement();

const face = document.querySelector('face-policy');
const status = document.getElementById('status');
let rest = null, frames = 0, moved = 0;

face.addEventListener('ready', (e) => { status.textContent = `three.js r${THREE.REVISION}; model ready on ${e.detail.backend.backend}`; });
face.addEventListener('error', (e) => { status.textContent = `${e.detail.code}: ${e.detail.message}`; });
face.addEventListener('frame', (e) => {
  const v = e.detail.vertices;
  rest ??= v.slice(); // frame 0 is the rest pose
  for (let i = 0; i < v.length; i += 3) moved = Math.max(moved, Math.hypot(v[i] - rest[i], v[i + 1] - rest[i + 1], v[i + 2] - rest[i + 2]));
  status.dataset.frames = String(++frames);
  status.dataset.movedMm = (moved * 1000).toFixed(2);
});
face.addEventListener('end', (e) => {
  status.textContent = `played ${e.detail.frames} frames; the lips moved up to ${(moved * 1000).toFixed(1)} mm`;
  status.dataset.ended = e.detail.reason;
});
document.getElementById('audio').addEventListener('change', (e) => {
  const file = e.target.files?.[0];
  if (!file) return;
  rest = null; frames = 0; moved = 0;
  delete status.dataset.ended;
  face.playFile(file).catch(() => {}); // failures arrive as `error` events
});
