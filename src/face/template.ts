import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { KTX2Loader } from 'three/examples/jsm/loaders/KTX2Loader.js';
import { MeshoptDecoder } from 'three/examples/jsm/libs/meshopt_decoder.module.js';
import { FacePolicyError } from '../core/errors';
import { checkGltfUris } from './gltf-uris';

/** The loaded template: the whole scene (eyes, teeth, ...) plus the one mesh the model drives. */
export interface FaceTemplate {
  scene: THREE.Group;
  /** The mesh whose vertices the model predicts. Its positions are plain Float32 from now on. */
  driven: THREE.Mesh;
  /** Rest positions of the driven mesh, in its local space (the model's vertex space). */
  restPositions: Float32Array;
  vertexCount: number;
  /** The template's own morph targets (position deltas by name), for inspecting poses. */
  targets: Map<string, Float32Array>;
}

export interface TemplateLoadOptions {
  /** Name of the mesh (or its node) the model drives. */
  drivenMesh: string;
  /** Directory that holds basis_transcoder.{js,wasm}, for KTX2 textures. */
  transcoderPath?: string;
  renderer?: THREE.WebGLRenderer;
  /**
   * false: leave out KTX2 (Basis) textures instead of transcoding them, and draw such surfaces in
   * a plain clay colour. three.js's Basis transcoder compiles code at run time, which a
   * Content-Security-Policy without 'unsafe-eval' forbids.
   */
  compressedTextures?: boolean;
}

/** Untextured surfaces (compressedTextures: false): a light clay tone instead of plain white. */
const CLAY = 0xcfc3b8;

/**
 * Parses a glTF file (binary or JSON, relative to `url`) with meshopt and KTX2 compression, or,
 * with `compressedTextures: false`, without its KTX2 textures and clay-coloured where they were.
 * The one glTF path of the template and of ArkitAvatar's heads.
 */
export async function parseGltf(data: ArrayBuffer, url: string, opts: Omit<TemplateLoadOptions, 'drivenMesh'>): Promise<THREE.Group> {
  const loader = new GLTFLoader();
  loader.setMeshoptDecoder(MeshoptDecoder);
  let ktx2: KTX2Loader | undefined;
  const skipKtx2 = opts.compressedTextures === false;
  if (skipKtx2) {
    // Replaces the built-in handler; GLTFLoader treats a texture that resolves to null as absent.
    loader.register(() => ({ name: 'KHR_texture_basisu', loadTexture: () => Promise.resolve(null as unknown as THREE.Texture) }));
  } else if (opts.renderer) {
    ktx2 = new KTX2Loader().setTranscoderPath(opts.transcoderPath ?? '/vendor/basis/').detectSupport(opts.renderer);
    loader.setKTX2Loader(ktx2);
  }
  try {
    const { scene } = await loader.parseAsync(data, url.slice(0, url.lastIndexOf('/') + 1));
    if (skipKtx2) {
      scene.traverse((o) => {
        const m = (o as THREE.Mesh).material as THREE.MeshStandardMaterial | undefined;
        if (m?.isMeshStandardMaterial && !m.map) m.color.setHex(CLAY);
      });
    }
    return scene;
  } finally {
    ktx2?.dispose();
  }
}

/**
 * Loads a glTF head. Works for uncompressed files as well as meshopt/KTX2-compressed ones, so the
 * template stays swappable. Any quantized positions are expanded to Float32 and morph targets are
 * dropped: the model supplies whole vertex frames, and leftover influences would add on top.
 */
export async function loadTemplate(data: ArrayBuffer, url: string, opts: TemplateLoadOptions): Promise<FaceTemplate> {
  checkGltfUris(data, url);
  let scene: THREE.Group;
  try {
    scene = await parseGltf(data, url, opts);
  } catch (e) {
    throw new FacePolicyError('template-invalid', `The template ${url} is not a readable glTF file: ${(e as Error).message}`);
  }
  let driven: THREE.Mesh | undefined;
  const names: string[] = [];
  scene.traverse((o) => {
    if (!(o as THREE.Mesh).isMesh) return;
    names.push(o.name || o.parent?.name || '(unnamed)');
    if (!driven && (o.name === opts.drivenMesh || o.parent?.name === opts.drivenMesh)) driven = o as THREE.Mesh;
  });
  if (!driven) {
    throw new FacePolicyError('template-invalid',
      `The template ${url} has no mesh named "${opts.drivenMesh}" (meshes: ${names.join(', ')}). ` +
      'Re-export the template or fix the manifest\'s template mesh name.');
  }
  const geometry = driven.geometry as THREE.BufferGeometry;
  const src = geometry.getAttribute('position');
  const vertexCount = src.count;
  const rest = new Float32Array(vertexCount * 3);
  // getX/Y/Z de-normalize quantized attributes for us.
  for (let i = 0; i < vertexCount; i++) {
    rest[i * 3] = src.getX(i); rest[i * 3 + 1] = src.getY(i); rest[i * 3 + 2] = src.getZ(i);
  }
  const position = new THREE.BufferAttribute(rest.slice(), 3);
  position.setUsage(THREE.DynamicDrawUsage);
  geometry.setAttribute('position', position);
  const normal = new THREE.BufferAttribute(new Float32Array(vertexCount * 3), 3);
  normal.setUsage(THREE.DynamicDrawUsage);
  geometry.setAttribute('normal', normal);
  const targets = new Map<string, Float32Array>();
  const morphs = geometry.morphAttributes.position ?? [];
  for (const [name, k] of Object.entries(driven.morphTargetDictionary ?? {})) {
    const m = morphs[k];
    if (!m) continue;
    const d = new Float32Array(vertexCount * 3);
    for (let i = 0; i < vertexCount; i++) {
      d[i * 3] = m.getX(i); d[i * 3 + 1] = m.getY(i); d[i * 3 + 2] = m.getZ(i);
      // glTF targets are relative; an absolute one is turned into a delta.
      if (!geometry.morphTargetsRelative) { d[i * 3] -= rest[i * 3]; d[i * 3 + 1] -= rest[i * 3 + 1]; d[i * 3 + 2] -= rest[i * 3 + 2]; }
    }
    targets.set(name, d);
  }
  geometry.morphAttributes = {};
  driven.morphTargetInfluences = undefined;
  driven.morphTargetDictionary = undefined;
  if (!geometry.index) geometry.setIndex([...Array(vertexCount).keys()]);
  // The driven mesh deforms beyond its rest bounds; culling on stale bounds would blink it out.
  driven.frustumCulled = false;
  return { scene, driven, restPositions: rest, vertexCount, targets };
}
