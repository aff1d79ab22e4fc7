import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import { loadTemplate, type FaceTemplate, type TemplateLoadOptions } from './template';
import { SeamAwareNormals } from './normals';
import { JawFollower } from './jaw';
import { createView, type View } from './view';

export interface CameraOptions {
  /** Vertical field of view, degrees (default 30). */
  fov?: number;
  /** Turn around the head, degrees; positive looks from the head's left (default 10.2). */
  yaw?: number;
  /** Degrees above the eyes (default 3.4). */
  pitch?: number;
  /** Distance as a multiple of the framing distance (default 1). */
  distance?: number;
}

/**
 * Points `camera` at `object` from the options' angles, at a distance that fits it (at distance 1
 * its bounding sphere just fills the view); returns the point looked at. The one camera framing.
 */
export function frameCamera(camera: THREE.PerspectiveCamera, object: THREE.Object3D, c: CameraOptions): THREE.Vector3 {
  const box = new THREE.Box3().setFromObject(object);
  const center = box.getCenter(new THREE.Vector3());
  const radius = Math.max(...box.getSize(new THREE.Vector3()).toArray()) * 0.5;
  camera.fov = c.fov ?? 30;
  const dist = (radius / Math.sin(THREE.MathUtils.degToRad(camera.fov / 2))) * 0.967 * (c.distance ?? 1);
  const yaw = THREE.MathUtils.degToRad(c.yaw ?? 10.2), pitch = THREE.MathUtils.degToRad(c.pitch ?? 3.4);
  camera.near = dist / 100;
  camera.far = dist * 100;
  camera.position.set(
    center.x + dist * Math.sin(yaw) * Math.cos(pitch),
    center.y + dist * Math.sin(pitch),
    center.z + dist * Math.cos(yaw) * Math.cos(pitch),
  );
  camera.lookAt(center);
  camera.updateProjectionMatrix();
  return center;
}

/**
 * A three.js view of the template head. It knows nothing about audio or models: callers hand it
 * whole vertex frames (`setVertices`) and it uploads positions and recomputed normals.
 */
export class FaceRenderer {
  readonly renderer: THREE.WebGLRenderer;
  readonly scene: THREE.Scene;
  readonly camera: THREE.PerspectiveCamera;
  private readonly view: View;
  private controls: OrbitControls;
  private template?: FaceTemplate;
  private cameraOptions: CameraOptions = {};
  private normals?: SeamAwareNormals;
  private jaw?: JawFollower;
  private running = false;
  /** Something changed since the last frame (camera, vertices, size): draw again. */
  private dirty = true;
  /** While true, every display frame is drawn (a stream is playing). */
  animating = false;
  /** Called once per display frame while animating, before rendering; it may call setVertices. */
  onBeforeRender?: (nowMs: number) => void;

  constructor(canvas: HTMLCanvasElement) {
    this.view = createView(canvas, 0x1d2127, () => { this.dirty = true; });
    ({ renderer: this.renderer, scene: this.scene, camera: this.camera } = this.view);
    // Soft three-point lighting: warm key, cool fill, a rim light to separate the head, and a
    // sky/ground ambient. No environment map: the skin is fully rough, so it would add only this
    // ambient, and pre-filtering one costs seconds of start-up on software-rendered WebGL.
    const fill = new THREE.DirectionalLight(0xdde8ff, 0.7);
    fill.position.set(-1.0, 0.2, 0.6);
    const rim = new THREE.DirectionalLight(0xffffff, 1.2);
    rim.position.set(0.0, 0.6, -1.0);
    this.camera.add(this.view.key, fill); // key and fill follow the camera so the face stays lit when orbiting
    this.scene.add(this.camera, rim);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = true;
    // A still face costs nothing: frames are drawn only when something moves.
    this.controls.addEventListener('change', () => { this.dirty = true; });
  }

  async load(data: ArrayBuffer, url: string, opts: Omit<TemplateLoadOptions, 'renderer'>): Promise<FaceTemplate> {
    if (this.template) this.scene.remove(this.template.scene);
    const template = await loadTemplate(data, url, { ...opts, renderer: this.renderer });
    this.template = template;
    const geometry = template.driven.geometry;
    this.normals = new SeamAwareNormals(template.restPositions, geometry.index!.array);
    this.jaw = JawFollower.create(template.scene, template.driven, template.restPositions);
    this.scene.add(template.scene);
    this.setVertices(template.restPositions);
    this.frame(template);
    return template;
  }

  /** Changes the camera (merged with the options set before) and frames the head again. */
  setCamera(camera: CameraOptions): void {
    this.cameraOptions = { ...this.cameraOptions, ...camera };
    if (this.template) this.frame(this.template);
  }

  private frame(template: FaceTemplate): void {
    template.scene.updateMatrixWorld(true);
    this.controls.target.copy(frameCamera(this.camera, template.driven, this.cameraOptions));
    this.controls.update();
    this.dirty = true;
  }

  /** Uploads one vertex frame (vertexCount*3 floats, the driven mesh's local space). */
  setVertices(vertices: ArrayLike<number>): void {
    const t = this.template;
    if (!t || !this.normals) return;
    const geometry = t.driven.geometry;
    const pos = geometry.getAttribute('position') as THREE.BufferAttribute;
    const nrm = geometry.getAttribute('normal') as THREE.BufferAttribute;
    (pos.array as Float32Array).set(vertices);
    this.normals.compute(vertices, nrm.array as Float32Array);
    this.jaw?.update(vertices, t.restPositions);
    pos.needsUpdate = true;
    nrm.needsUpdate = true;
    this.dirty = true;
  }

  get vertexCount(): number {
    return this.template?.vertexCount ?? 0;
  }

  /** The driven mesh's current positions (a copy). */
  currentVertices(): Float32Array {
    const pos = this.template?.driven.geometry.getAttribute('position');
    return pos ? new Float32Array(pos.array as Float32Array) : new Float32Array();
  }

  start(): void {
    if (this.running) return;
    this.running = true;
    this.renderer.setAnimationLoop((now) => {
      if (this.animating) this.onBeforeRender?.(now);
      this.controls.update(); // applies damping; fires 'change' while the camera still moves
      if (!this.dirty && !this.animating) return;
      this.dirty = false;
      this.renderer.render(this.scene, this.camera);
    });
  }

  stop(): void {
    this.running = false;
    this.renderer.setAnimationLoop(null);
  }

  dispose(): void {
    this.stop();
    this.controls.dispose();
    this.view.dispose();
  }
}
