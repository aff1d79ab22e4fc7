/**
 * FacePolicy as a library: a talking face for any page, from raw audio, entirely in the browser.
 *
 *   import { defineFacePolicyElement } from 'facepolicy';
 *   defineFacePolicyElement();   // <face-policy model="/models/default/" src="hello.wav" autoplay>
 *
 * or, without the element: `const face = createFace(container, { model: '/models/default/' })`.
 * docs/embedding.md has the whole API, the asset layout and the Content-Security-Policy it needs.
 */
export { createFace } from './embed/create';
export { FacePolicyElement, defineFacePolicyElement } from './embed/element';
export { FacePlayer } from './embed/face-player';
export type {
  AudioInput, CameraOptions, EndDetail, ErrorDetail, FaceEventMap, FaceOptions, FrameDetail, ReadyDetail,
} from './embed/face-player';
export { sharedWorkerCount } from './embed/shared-model';
export { FacePolicyError, type FacePolicyErrorCode } from './errors';
export { ARKIT_BLENDSHAPES, applyArkitWeights, createArkitSolver, solveArkitWeights } from './face/arkit-solve';
export type { ArkitSolver } from './face/arkit-solve';
export { decodeFramesFile } from './export/frames-file';
export type { BackendInfo, BackendPreference } from '../workers/protocol';
export type { LoadProgress } from './model/loader';
export { ArkitAvatar, type ArkitAvatarOptions } from './embed/arkit-avatar';
