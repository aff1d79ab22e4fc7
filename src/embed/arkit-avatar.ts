import * as THREE from 'three';
import { FacePolicyError } from '../core/errors';
import { ARKIT_BLENDSHAPES } from '../face/arkit-solve';
import { frameCamera } from '../face/FaceRenderer';
import { parseGltf } from '../face/template';
import { defaultAssetsBase } from '../player/assets';

export interface ArkitAvatarOptions {
  /** URL of the library's runtime files (basis/ for KTX2 textures); default: next to the library. */
  assetsBase?: string;
  background?: string;
  /** "plain": leave out KTX2 (Basis) textures, as FaceOptions.textures (strict CSP). */
  textures?: 'all' | 'plain';
}

/**
 * Any glTF head whose morph targets carry ARKit names (Ready Player Me, VRM conversions, the
 * template itself), drawn on a canvas and posed by ARKit weights — e.g. the `arkitWeights` of a
 * face's `frame` events. Every mesh with a target of that name gets the weight (heads often split
 * eyes, teeth and tongue into meshes of their own).
 */
export class ArkitAvatar {
  private readonly scene = new THREE.Scene();
  private readonly camera = new THREE.PerspectiveCamera(30, 1, 0.001, 100);
  private readonly targets = new Map<string, { mesh: THREE.Mesh; index: number }[]>();
  private readonly resizeObserver: ResizeObserver;
  private frameRequest = 0;

  private constructor(private readonly canvas: HTMLCanvasElement, private readonly renderer: THREE.WebGLRenderer, root: THREE.Object3D, background?: string) {
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
    this.renderer.outputColorSpace = THREE.SRGBColorSpace;
    this.renderer.toneMapping = THREE.ACESFilmicToneMapping;
    this.scene.background = new THREE.Color(background ?? 0x1d2127);
    this.scene.add(new THREE.HemisphereLight(0xf4f1ee, 0x4a423c, 1.4));
    const key = new THREE.DirectionalLight(0xfff1e0, 2.2);
    key.position.set(0.6, 0.8, 1.0);
    this.scene.add(key, root);
    root.traverse((o) => {
      const mesh = o as THREE.Mesh;
      if (!mesh.isMesh || !mesh.morphTargetDictionary) return;
      mesh.frustumCulled = false; // morphs move vertices beyond the rest bounds
      for (const [name, index] of Object.entries(mesh.morphTargetDictionary)) {
        const list = this.targets.get(name) ?? [];
        list.push({ mesh, index });
        this.targets.set(name, list);
      }
    });
    frameCamera(this.camera, root, { yaw: 0, pitch: 0, distance: 0.95 / 0.967 }); // straight on, a little closer
    this.resizeObserver = new ResizeObserver(() => this.resize());
    this.resizeObserver.observe(canvas);
    this.resize();
  }

  /** Loads the head at `url` (binary or JSON glTF, meshopt and KTX2 compression supported). */
  static async load(canvas: HTMLCanvasElement, url: string, opts: ArkitAvatarOptions = {}): Promise<ArkitAvatar> {
    const renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
    const transcoderPath = new URL('basis/', new URL(opts.assetsBase ?? defaultAssetsBase(), document.baseURI)).href;
    try {
      const abs = new URL(url, document.baseURI).href;
      const res = await fetch(abs);
      if (!res.ok) throw new Error(`HTTP ${res.status} ${res.statusText}`);
      const scene = await parseGltf(await res.arrayBuffer(), abs, { renderer, transcoderPath, compressedTextures: opts.textures !== 'plain' });
      const avatar = new ArkitAvatar(canvas, renderer, scene, opts.background);
      const known = ARKIT_BLENDSHAPES.filter((n) => avatar.targets.has(n));
      if (known.length === 0) {
        avatar.dispose();
        throw new FacePolicyError('template-invalid', `${url} has no morph targets with ARKit names (jawOpen, mouthClose, …); it cannot be driven by ARKit weights.`);
      }
      avatar.render();
      return avatar;
    } catch (e) {
      renderer.dispose();
      if (e instanceof FacePolicyError) throw e;
      throw new FacePolicyError('template-invalid', `The avatar ${url} could not be loaded: ${(e as Error).message}`);
    }
  }

  /** The ARKit names this head has targets for. */
  get names(): string[] {
    return ARKIT_BLENDSHAPES.filter((n) => this.targets.has(n));
  }

  /** Poses the head: `weights[k]` for `names[k]` (default: the 52 ARKit names in the usual order). */
  setWeights(weights: ArrayLike<number>, names: readonly string[] = ARKIT_BLENDSHAPES): void {
    for (let k = 0; k < names.length; k++) {
      for (const { mesh, index } of this.targets.get(names[k]) ?? []) mesh.morphTargetInfluences![index] = weights[k];
    }
    // Weights can arrive several per display frame (a busy page catching up): draw once per frame.
    this.frameRequest ||= requestAnimationFrame(() => { this.frameRequest = 0; this.render(); });
  }

  /** The current weight of a target (the first mesh that has it). */
  weight(name: string): number {
    const t = this.targets.get(name)?.[0];
    return t ? t.mesh.morphTargetInfluences![t.index] : 0;
  }

  private render(): void {
    this.renderer.render(this.scene, this.camera);
  }

  private resize(): void {
    const w = this.canvas.clientWidth || 1, h = this.canvas.clientHeight || 1;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  dispose(): void {
    cancelAnimationFrame(this.frameRequest);
    this.resizeObserver.disconnect();
    this.renderer.dispose();
  }
}
