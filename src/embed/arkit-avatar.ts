import * as THREE from 'three';
import { FacePolicyError } from '../core/errors';
import { ARKIT_BLENDSHAPES } from '../face/arkit-solve';
import { frameCamera } from '../face/FaceRenderer';
import { parseGltf } from '../face/template';
import { createView, type View } from '../face/view';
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
  private readonly targets = new Map<string, { mesh: THREE.Mesh; index: number }[]>();
  private frameRequest = 0;

  private constructor(private readonly view: View, root: THREE.Object3D) {
    view.scene.add(view.key, root);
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
    frameCamera(view.camera, root, { yaw: 0, pitch: 0, distance: 0.95 / 0.967 }); // straight on, a little closer
  }

  /** Loads the head at `url` (binary or JSON glTF, meshopt and KTX2 compression supported). */
  static async load(canvas: HTMLCanvasElement, url: string, opts: ArkitAvatarOptions = {}): Promise<ArkitAvatar> {
    let avatar: ArkitAvatar | undefined;
    const view = createView(canvas, opts.background ?? 0x1d2127, () => avatar?.render());
    const transcoderPath = new URL('basis/', new URL(opts.assetsBase ?? defaultAssetsBase(), document.baseURI)).href;
    try {
      const abs = new URL(url, document.baseURI).href;
      const res = await fetch(abs);
      if (!res.ok) throw new Error(`HTTP ${res.status} ${res.statusText}`);
      const scene = await parseGltf(await res.arrayBuffer(), abs, { renderer: view.renderer, transcoderPath, compressedTextures: opts.textures !== 'plain' });
      const made = (avatar = new ArkitAvatar(view, scene));
      if (made.names.length === 0) {
        throw new FacePolicyError('template-invalid', `${url} has no morph targets with ARKit names (jawOpen, mouthClose, …); it cannot be driven by ARKit weights.`);
      }
      made.render();
      return made;
    } catch (e) {
      view.dispose(); // the avatar's too, if it was made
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
    this.view.renderer.render(this.view.scene, this.view.camera);
  }

  dispose(): void {
    cancelAnimationFrame(this.frameRequest);
    this.view.dispose();
  }
}
