import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { KTX2Loader } from 'three/examples/jsm/loaders/KTX2Loader.js';
import { MeshoptDecoder } from 'three/examples/jsm/libs/meshopt_decoder.module.js';
import { FacePolicyError } from '../errors';
import { ARKIT_BLENDSHAPES } from '../face/arkit-solve';
import { defaultAssetsBase } from './assets';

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
    const box = new THREE.Box3().setFromObject(root);
    const center = box.getCenter(new THREE.Vector3());
    const radius = Math.max(...box.getSize(new THREE.Vector3()).toArray()) * 0.5;
    const dist = (radius / Math.sin(THREE.MathUtils.degToRad(15))) * 0.95;
    this.camera.near = dist / 100;
    this.camera.far = dist * 100;
    this.camera.position.set(center.x, center.y, center.z + dist);
    this.camera.lookAt(center);
    this.resizeObserver = new ResizeObserver(() => this.resize());
    this.resizeObserver.observe(canvas);
    this.resize();
  }

  /** Loads the head at `url` (binary or JSON glTF, meshopt and KTX2 compression supported). */
  static async load(canvas: HTMLCanvasElement, url: string, opts: ArkitAvatarOptions = {}): Promise<ArkitAvatar> {
    const loader = new GLTFLoader();
    loader.setMeshoptDecoder(MeshoptDecoder);
    const renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
    const assets = new URL(opts.assetsBase ?? defaultAssetsBase(), document.baseURI);
    const ktx2 = new KTX2Loader().setTranscoderPath(new URL('basis/', assets).href).detectSupport(renderer);
    if (opts.textures === 'plain') {
      // GLTFLoader treats a texture that resolves to null as absent (see face/template.ts).
      loader.register(() => ({ name: 'KHR_texture_basisu', loadTexture: () => Promise.resolve(null as unknown as THREE.Texture) }));
    } else {
      loader.setKTX2Loader(ktx2);
    }
    try {
      const gltf = await loader.loadAsync(new URL(url, document.baseURI).href);
      if (opts.textures === 'plain') {
        gltf.scene.traverse((o) => {
          const m = (o as THREE.Mesh).material as THREE.MeshStandardMaterial | undefined;
          if (m?.isMeshStandardMaterial && !m.map) m.color.setHex(0xcfc3b8);
        });
      }
      const avatar = new ArkitAvatar(canvas, renderer, gltf.scene, opts.background);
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
    } finally {
      ktx2.dispose();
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
