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
export { FacePolicyElement, defineFacePolicyElement, type FacePolicyElementEventMap, type ProgressDetail } from './embed/element';
export type { FacePolicyAttributeName, FacePolicyAttributes, FacePolicyProperties } from './embed/attributes';
export { ARKIT_BLENDSHAPES, applyArkitWeights, createArkitSolver, solveArkitWeights } from './face/arkit-solve';
export type { ArkitSolver } from './face/arkit-solve';
export { decodeFramesFile } from './export/frames-file';
export { ArkitAvatar, type ArkitAvatarOptions } from './embed/arkit-avatar';
export { FacePlayer } from './player/face-player';
export type {
  AttachOptions, AttachSource, AudioInput, EndDetail, ErrorDetail, FaceEventMap, FaceOptions, FrameDetail, LiveStatusDetail,
  PcmChunk, ReadyDetail, StatusDetail, StepDetail,
} from './player/events';
export type { CaptureStatus } from './player/capture-session';
export type { PushStatus } from './player/push-session';
export type { CameraOptions } from './face/FaceRenderer';
export { sharedWorkerCount } from './player/shared-model';
export { FacePolicyError, type FacePolicyErrorCode } from './core/errors';
export type { BackendInfo, BackendPreference } from './core/protocol';
export type { LoadProgress } from './player/model-loader';
