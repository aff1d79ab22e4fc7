import { execFileSync } from 'node:child_process';
import { resolve } from 'node:path';

// Real audio files made by sox/ffmpeg/espeak-ng, regenerated only when the script changes.
export default function setup(): void {
  execFileSync('bash', [resolve(import.meta.dirname, '../fixtures/make-fixtures.sh')], { stdio: 'inherit' });
}
