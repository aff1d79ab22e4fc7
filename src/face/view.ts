import * as THREE from 'three';

/** A WebGL renderer, scene and camera on a canvas, kept at the canvas's size. */
export interface View {
  renderer: THREE.WebGLRenderer;
  scene: THREE.Scene;
  camera: THREE.PerspectiveCamera;
  /** The warm key light (not yet added: the caller decides whether it follows the camera). */
  key: THREE.DirectionalLight;
  /** Stops following the canvas's size and frees WebGL. */
  dispose(): void;
}

/**
 * The settings every view here shares: tone mapping, sRGB output, the background, a sky/ground
 * ambient and a warm key light. `onResize` runs after each resize (and once now).
 */
export function createView(canvas: HTMLCanvasElement, background: THREE.ColorRepresentation, onResize: () => void): View {
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
  renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
  renderer.toneMapping = THREE.ACESFilmicToneMapping;
  renderer.outputColorSpace = THREE.SRGBColorSpace;
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(background);
  scene.add(new THREE.HemisphereLight(0xf4f1ee, 0x4a423c, 1.4));
  const key = new THREE.DirectionalLight(0xfff1e0, 2.2);
  key.position.set(0.6, 0.8, 1.0);
  const camera = new THREE.PerspectiveCamera(30, 1, 0.001, 100);
  const resize = () => {
    const w = canvas.clientWidth || 1, h = canvas.clientHeight || 1;
    renderer.setSize(w, h, false);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    onResize();
  };
  const observer = new ResizeObserver(resize);
  observer.observe(canvas);
  resize();
  return { renderer, scene, camera, key, dispose: () => { observer.disconnect(); renderer.dispose(); } };
}
