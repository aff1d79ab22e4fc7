import { FacePolicyError } from '../core/errors';

/** SubtleCrypto's SHA-256 of a buffer, as lowercase hex (the manifest's form). */
export async function sha256Hex(data: ArrayBuffer): Promise<string> {
  const digest = await crypto.subtle.digest('SHA-256', data);
  return Array.from(new Uint8Array(digest), (b) => b.toString(16).padStart(2, '0')).join('');
}

export async function verifySha256(data: ArrayBuffer, expected: string, url: string): Promise<void> {
  const actual = await sha256Hex(data);
  if (actual !== expected) {
    throw new FacePolicyError('hash-mismatch',
      `${url} failed its integrity check: sha256 ${actual.slice(0, 16)}… but the manifest expects ${expected.slice(0, 16)}…. ` +
      'The file is corrupt or from another export; re-export or re-download the model folder.');
  }
}
