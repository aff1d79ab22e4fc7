import { execFileSync } from 'node:child_process';
import { existsSync } from 'node:fs';
import { resolve } from 'node:path';

const ROOT = resolve(import.meta.dirname, '../..');
export const PYTHON = resolve(ROOT, '.venv/bin/python');

/**
 * Runs a snippet against the Python reference implementation (the training package) and returns
 * what it prints as JSON. The snippet reads its input from the variable `inp`.
 */
export function runPython<T>(code: string, input: unknown): T {
  if (!existsSync(PYTHON)) throw new Error(`${PYTHON} is missing: run the setup script, which creates the venv`);
  const program = `import json, sys\nimport numpy as np\ninp = json.loads(sys.stdin.read())\n${code}`;
  const out = execFileSync(PYTHON, ['-c', program], {
    input: JSON.stringify(input), cwd: ROOT, encoding: 'utf8',
    env: { ...process.env, OMP_NUM_THREADS: '1' }, maxBuffer: 64 << 20,
  });
  return JSON.parse(out) as T;
}
