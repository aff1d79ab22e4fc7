import { resolve } from 'node:path';
import { describe, expect, it } from 'vitest';
import { findCycles, importGraph, readSources, specifiers } from './import-graph';

const ROOT = resolve(import.meta.dirname, '../..');
const graph = importGraph(readSources(ROOT, ['src', 'workers']));

describe('the import graph of src/ and workers/', () => {
  it('has no cycle', () => {
    expect(graph.size).toBeGreaterThan(40);
    expect(findCycles(graph).map((c) => c.join(' -> '))).toEqual([]);
  });

  it('finds a cycle when there is one', () => {
    const files = new Map([
      ['src/a.ts', "import { b } from './b';\nexport const a = 1;"],
      ['src/b.ts', "import type { C } from './c/index';\nexport const b = 2;"],
      ['src/c/index.ts', "export * from '../a';\n// import { x } from '../d';"],
      ['src/d.ts', "const m = await import('./a');"],
    ]);
    expect(findCycles(importGraph(files))).toEqual([['src/a.ts', 'src/b.ts', 'src/c/index.ts', 'src/a.ts']]);
    files.set('src/a.ts', "import x from './d.ts?worker';");
    expect(findCycles(importGraph(files))).toEqual([['src/a.ts', 'src/d.ts', 'src/a.ts']]);
  });

  it('reads every form of import specifier', () => {
    expect(specifiers(`import a from './a';
import type { B } from "./b";
import './c.css';
export { d } from './d';
export * as e from './e';
import {
  f,
  type F,
} from './f';
const g = await import('./g');
/* import { h } from './h'; */`)).toEqual(['./a', './b', './c.css', './d', './e', './f', './g']);
  });

  it('keeps the layers apart: core/ imports only core/, workers/ reads only core/, src/ only the worker entry', () => {
    const edges = [...graph].flatMap(([from, tos]) => tos.map((to) => [from, to] as const));
    const outside = (prefix: string, allowed: string[]) => edges
      .filter(([from, to]) => from.startsWith(prefix) && !allowed.some((a) => to.startsWith(a)))
      .map(([from, to]) => `${from} -> ${to}`);
    expect(outside('src/core/', ['src/core/'])).toEqual([]);
    expect(outside('workers/', ['workers/', 'src/core/'])).toEqual([]);
    // (imported twice there: as the worker's constructor and as its URL)
    expect([...new Set(edges.filter(([from, to]) => from.startsWith('src/') && to.startsWith('workers/')).map(([from, to]) => `${from} -> ${to}`))])
      .toEqual(['src/player/inference-client.ts -> workers/inference.worker.ts']);
    // Lower layers never reach up: audio, face and export know nothing of the runtime or the pages.
    for (const low of ['src/audio/', 'src/face/', 'src/export/']) expect(outside(low, ['src/core/', 'src/audio/', 'src/face/', 'src/export/'])).toEqual([]);
    expect(outside('src/player/', ['src/core/', 'src/audio/', 'src/face/', 'src/export/', 'src/player/', 'workers/inference.worker.ts'])).toEqual([]);
    expect(outside('src/embed/', ['src/core/', 'src/face/', 'src/player/', 'src/embed/'])).toEqual([]);
    // No packages either (three, onnxruntime-web); that it needs no DOM, tsconfig.core.json checks.
    const packages = [...readSources(ROOT, ['src/core'])].flatMap(([f, s]) => specifiers(s).filter((x) => !x.startsWith('.')).map((x) => `${f}: ${x}`));
    expect(packages).toEqual([]);
  });
});
