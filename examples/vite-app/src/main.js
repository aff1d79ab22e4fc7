// The app has three.js of its own (the meter beside the face); facepolicy uses that same copy:
// three is its peer dependency, so the bundler resolves both imports to one module.
import * as THREE from 'three';
import { defineFacePolicyElement } from 'facepolicy';

defineFacePolicyElement();

const face = document.querySelector('face-policy');
const status = document.getElementById('status');

// The meter: a bar as tall as the largest vertex movement of the current frame (0..10 mm).
const renderer = new THREE.WebGLRenderer({ canvas: document.getElementById('meter') });
const scene = new THREE.Scene();
const camera = new THREE.OrthographicCamera(0, 1, 1, 0, -1, 1);
const bar = new THREE.Mesh(new THREE.PlaneGeometry(0.6, 1).translate(0.5, 0.5, 0), new THREE.MeshBasicMaterial({ color: 0xe0a060 }));
bar.scale.y = 0.001;
scene.add(bar);
renderer.render(scene, camera);

let rest = null;
let frames = 0;
let moved = 0; // the largest movement of any vertex from the rest pose so far, metres
let drawRequest = 0;

face.addEventListener('ready', (e) => {
  status.textContent = `three.js r${THREE.REVISION}; model ready on ${e.detail.backend.backend}`;
});
face.addEventListener('error', (e) => { status.textContent = `${e.detail.code}: ${e.detail.message}`; });
face.addEventListener('frame', (e) => {
  const v = e.detail.vertices;
  rest ??= v.slice(); // frame 0 is the rest pose
  let now = 0;
  for (let i = 0; i < v.length; i += 3) now = Math.max(now, Math.hypot(v[i] - rest[i], v[i + 1] - rest[i + 1], v[i + 2] - rest[i + 2]));
  moved = Math.max(moved, now);
  frames++;
  bar.scale.y = Math.max(0.001, Math.min(1, now / 0.01));
  drawRequest ||= requestAnimationFrame(() => { drawRequest = 0; renderer.render(scene, camera); });
  status.dataset.frames = String(frames);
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
