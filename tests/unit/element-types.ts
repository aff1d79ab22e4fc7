/**
 * Type-level checks of `<face-policy>`'s typings, compiled by `tsc --noEmit` (never run): the
 * reflected properties, the event details and the error codes a page gets from the library.
 */
import type { FacePolicyAttributes, FacePolicyElement, FacePolicyErrorCode, ProgressDetail } from '../../src/lib';

type Equal<A, B> = (<T>() => T extends A ? 1 : 2) extends (<T>() => T extends B ? 1 : 2) ? true : false;
const assert = <T extends true>(): T => true as T;

export function properties(): void {
  const el = document.querySelector('face-policy')!;
  el.ddimSteps = 2;
  el.ddimSteps = null;
  el.model = '/models/default/';
  el.autoplay = true;
  el.allowCrossOrigin = false;
  el.backend = 'webgpu';
  el.textures = 'plain';
  el.cameraYaw = 10;
  el.closureGuidance = false;
  const guided: boolean = el.closureGuidance;
  void guided;
  el.articulationGain = 1.5;
  el.articulationGain = null;
  const gain: number | null = el.articulationGain;
  void gain;
  const steps: number | null = el.ddimSteps;
  const yaw: number | null = el.cameraYaw;
  void [steps, yaw];
  // @ts-expect-error not a backend
  el.backend = 'gpu';
  // @ts-expect-error a number property
  el.ddimSteps = '2';
  // @ts-expect-error a boolean property
  el.arkit = 'yes';
  // @ts-expect-error a boolean property, though its attribute holds "on" or "off"
  el.closureGuidance = 'off';
  // @ts-expect-error a number property
  el.articulationGain = '1.5';
  const made: FacePolicyElement = document.createElement('face-policy');
  void made;
}

export function events(el: FacePolicyElement): void {
  el.addEventListener('progress', (e) => {
    const d: ProgressDetail = e.detail;
    const f: number = d.fraction;
    const bytes: number = d.loaded + d.total;
    void [f, bytes, d.file];
  });
  el.addEventListener('error', (e) => {
    const code: FacePolicyErrorCode = e.detail.code;
    const message: string = e.detail.message;
    void [code, message];
    if (e.detail.code === 'worker-died') return;
    // @ts-expect-error not a FacePolicyErrorCode
    if (e.detail.code === 'no-such-code') return;
  });
  const onReady = (e: CustomEvent<{ fps: number }>) => void e.detail.fps;
  el.addEventListener('ready', onReady);
  el.removeEventListener('ready', onReady);
}

/** The codes, all of them: a new code makes this switch fail to compile until it is listed in docs/embedding.md too. */
export function describeCode(code: FacePolicyErrorCode): string {
  switch (code) {
    case 'manifest-invalid': case 'model-load-failed': case 'hash-mismatch': case 'file-too-large':
    case 'download-stalled': case 'template-invalid': return 'model';
    case 'audio-unsupported': case 'audio-corrupt': case 'audio-truncated': case 'audio-empty':
    case 'audio-too-large': return 'audio';
    case 'mic-permission': case 'mic-missing': case 'mic-failed': return 'microphone';
    case 'webgpu-lost': case 'inference-failed': case 'worker-died': case 'worker-hung': case 'golden-mismatch': return 'inference';
    case 'export-failed': case 'recording-unsupported': return 'export';
    default: { const none: never = code; return none; }
  }
}

/** Markup attributes as a framework writes them (JSX, Vue templates). */
export const markup: FacePolicyAttributes = { model: '/models/default/', 'ddim-steps': 2, steps: '2', autoplay: true, arkit: '', backend: 'wasm', 'camera-yaw': 10, 'closure-guidance': 'off', 'articulation-gain': 1.5 };
// @ts-expect-error not a textures value
export const badMarkup: FacePolicyAttributes = { textures: 'ktx2' };
// @ts-expect-error closure-guidance is "on" or "off"
export const badGuidance: FacePolicyAttributes = { 'closure-guidance': true };

export const checks = [
  assert<Equal<FacePolicyElement['ddimSteps'], number | null>>(),
  assert<Equal<FacePolicyElement['backend'], 'auto' | 'wasm' | 'webgpu'>>(),
  assert<Equal<FacePolicyElement['closureGuidance'], boolean>>(),
  assert<Equal<FacePolicyElement['articulationGain'], number | null>>(),
  assert<Equal<HTMLElementTagNameMap['face-policy'], FacePolicyElement>>(),
];
