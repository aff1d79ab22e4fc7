import { execFileSync } from 'node:child_process';
import { resolve } from 'node:path';

export default function setup(): void {
  execFileSync('bash', [resolve(import.meta.dirname, '../fixtures/make-fixtures.sh')], { stdio: 'inherit' });
}
