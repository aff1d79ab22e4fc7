// The library animates its template and solves the 52 ARKit weights of every frame (`arkit`);
// this page owns a three.js scene with a different head and poses it from the `frame` events.
import * as THREE from 'three';
import { ARKIT_BLENDSHAPES, defineFacePolicyElement } from 'facepolicy';
import { createArkitHead, setArkitWeights } from './head.js';

defineFacePolicyElement();

const canvas = document.getElementById('head');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1d2127);
const camera = new THREE.PerspectiveCamera(30, canvas.width / canvas.height, 0.1, 20);
camera.position.set(0.9, 0.35, 4.6);
camera.lookAt(0, 0, 0);
scene.add(new THREE.HemisphereLight(0xffffff, 0x303040, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 2.2);
sun.position.set(1.5, 2, 3);
scene.add(sun);

const head = createArkitHead();
scene.add(head.group);
const missing = ARKIT_BLENDSHAPES.filter((n) => !head.names.includes(n));
if (missing.length) throw new Error(`the head lacks ARKit targets: ${missing.join(', ')}`);

// Weights can come several per display frame when the page is busy: draw once per frame.
let drawRequest = 0;
const draw = () => { drawRequest ||= requestAnimationFrame(() => { drawRequest = 0; renderer.render(scene, camera); }); };
draw();

const face = document.querySelector('face-policy');
const status = document.getElementById('status');
let frames = 0, maxJaw = 0;
face.addEventListener('ready', () => { status.textContent = 'ready: choose a speech file'; });
face.addEventListener('error', (e) => { status.textContent = `${e.detail.code}: ${e.detail.message}`; });
face.addEventListener('frame', (e) => {
  const weights = e.detail.arkitWeights; // ARKIT_BLENDSHAPES order, 0..1
  if (!weights) return;
  setArkitWeights(head.group, ARKIT_BLENDSHAPES, weights);
  draw();
  frames++;
  maxJaw = Math.max(maxJaw, weights[ARKIT_BLENDSHAPES.indexOf('jawOpen')]);
  status.dataset.frames = String(frames);
  status.dataset.maxJaw = maxJaw.toFixed(3);
});
face.addEventListener('end', (e) => {
  status.textContent = `played ${e.detail.frames} frames; jawOpen up to ${maxJaw.toFixed(2)}`;
  status.dataset.ended = e.detail.reason;
});
document.getElementById('audio').addEventListener('change', (e) => {
  const file = e.target.files?.[0];
  if (!file) return;
  frames = 0; maxJaw = 0;
  delete status.dataset.ended;
  face.playFile(file).catch(() => {}); // failures arrive as `error` events
});

// For tests and the console: the page's head, and a redraw after posing it by hand.
window.secondHead = { group: head.group, names: head.names, draw };
