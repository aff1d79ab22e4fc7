/** A small scrolling line plot on a 2D canvas (the live mouth-opening trace). */
export class LivePlot {
  private readonly values: Float32Array;
  private head = 0;
  private count = 0;
  private readonly ctx: CanvasRenderingContext2D;

  constructor(private readonly canvas: HTMLCanvasElement, capacity = 240, private readonly unit = '') {
    this.values = new Float32Array(capacity);
    this.ctx = canvas.getContext('2d')!;
  }

  push(v: number): void {
    this.values[this.head] = v;
    this.head = (this.head + 1) % this.values.length;
    this.count = Math.min(this.count + 1, this.values.length);
  }

  draw(): void {
    const { ctx, canvas } = this;
    const w = canvas.width, h = canvas.height;
    ctx.clearRect(0, 0, w, h);
    if (this.count < 2) return;
    // Auto-scaled, with the rest pose (0) as baseline: a closing mouth goes below it.
    let max = 1e-9, min = 0;
    for (let k = 0; k < this.count; k++) { max = Math.max(max, this.values[k]); min = Math.min(min, this.values[k]); }
    const scale = (h - 16) / (max - min);
    const base = h - 4 + min * scale;
    ctx.strokeStyle = '#3a424c';
    ctx.beginPath();
    ctx.moveTo(0, base);
    ctx.lineTo(w, base);
    ctx.stroke();
    ctx.strokeStyle = '#6cb6ff';
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    const n = this.values.length;
    for (let k = 0; k < this.count; k++) {
      const v = this.values[(this.head - this.count + k + n) % n];
      const x = (k / (n - 1)) * w;
      const y = base - v * scale;
      if (k === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
    }
    ctx.stroke();
    ctx.fillStyle = '#9aa3ad';
    ctx.font = '10px system-ui';
    ctx.fillText(`max ${max.toFixed(1)}${this.unit}`, 4, 10);
  }
}
