import type { LoadProgress } from '../player/model-loader';

/** The element's `progress`: the bytes so far, and the load's progress as a fraction. */
export interface ProgressDetail extends LoadProgress {
  /** 0..1, never decreasing within one load, exactly 1 (once) just before `ready`. */
  fraction: number;
}

/**
 * One load's progress as a fraction (DOM-free). The downloads are most of a load and count up to
 * 0.95 (their total grows while the responses' sizes arrive, so the fraction is held where it
 * was rather than fall back); the rest (sha256, template, sessions, warm-up) ends with `ready`,
 * where it is exactly 1.
 */
export class ProgressFraction {
  private fraction = 0;
  private last: LoadProgress = { loaded: 0, total: 0, file: '' };

  /** A new load starts from 0. */
  reset(): void {
    this.fraction = 0;
    this.last = { loaded: 0, total: 0, file: '' };
  }

  /** The detail of a download's `progress`. */
  bytes(p: LoadProgress): ProgressDetail {
    this.last = p;
    const done = p.total > 0 ? Math.min(1, Math.max(0, p.loaded / p.total)) : 0;
    this.fraction = Math.max(this.fraction, 0.95 * done);
    return { ...p, fraction: this.fraction };
  }

  /** The last `progress` of a load (the model is ready); the next load starts from 0. */
  ready(): ProgressDetail {
    const b = this.last;
    this.reset();
    return { loaded: Math.max(b.loaded, b.total), total: Math.max(b.loaded, b.total), file: b.file, fraction: 1 };
  }
}
