/**
 * Every failure a user can hit, with a code the UI and tests can rely on and a message that says
 * what was wrong and what to do.
 */
export type FacePolicyErrorCode =
  | 'manifest-invalid'
  | 'model-load-failed'
  | 'hash-mismatch'
  | 'file-too-large'
  | 'download-stalled'
  | 'template-invalid'
  | 'audio-unsupported'
  | 'audio-corrupt'
  | 'audio-truncated'
  | 'audio-empty'
  | 'audio-too-large'
  | 'mic-permission'
  | 'mic-missing'
  | 'mic-failed'
  | 'webgpu-lost'
  | 'inference-failed'
  | 'worker-died'
  | 'worker-hung'
  | 'golden-mismatch'
  | 'export-failed'
  | 'recording-unsupported';

export class FacePolicyError extends Error {
  readonly code: FacePolicyErrorCode;
  constructor(code: FacePolicyErrorCode, message: string) {
    super(message);
    this.name = 'FacePolicyError';
    this.code = code;
  }
}

export function toFacePolicyError(e: unknown, fallback: FacePolicyErrorCode, context: string): FacePolicyError {
  if (e instanceof FacePolicyError) return e;
  const msg = e instanceof Error ? e.message : String(e);
  return new FacePolicyError(fallback, `${context}: ${msg}`);
}
