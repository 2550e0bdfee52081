
(function(){
const D = JSON.parse(document.getElementById('viewer-data').textContent);
const status = document.getElementById('status');
const view = document.getElementById('view'), vctx = view.getContext('2d');
const slider = document.getElementById('scrub'), play = document.getElementById('play');
const speedSel = document.getElementById('speed'), readout = document.getElementById('readout');
const showGaze = document.getElementById('show-gaze'), showMap = document.getElementById('show-map');
const values = document.getElementById('values');
const traces = document.getElementById('traces'), tctx = traces.getContext('2d');
const S = D.scale, W = D.width, H = D.height, N = D.shown.length;
view.width = W * S; view.height = H * S;
slider.max = N - 1;
if (!D.gaze) { showGaze.disabled = true; showGaze.checked = false; }
if (!D.maps) { showMap.disabled = true; showMap.checked = false; }
const load = src => { const im = new Image(); im.src = src; return im; };
const frames = D.frames.map(load), maps = D.maps ? D.maps.map(load) : null;
const heat = document.createElement('canvas'); heat.width = W; heat.height = H;
const hctx = heat.getContext('2d', {willReadFrequently: true});
let pos = 0, playing = false, last = null, carry = 0;

function drawMap(i) {
  hctx.clearRect(0, 0, W, H); hctx.drawImage(maps[i], 0, 0);
  const img = hctx.getImageData(0, 0, W, H), p = img.data;
  for (let k = 0; k < p.length; k += 4) {  // the report's overlay: red, alpha 0.6 at the peak
    const v = p[k] / 255; p[k] = 255; p[k + 1] = Math.round(40 * v); p[k + 2] = 0;
    p[k + 3] = Math.round(153 * v);
  }
  hctx.putImageData(img, 0, 0);
  vctx.imageSmoothingEnabled = true; vctx.drawImage(heat, 0, 0, W * S, H * S);
}

function gazeAt(f) {
  if (!D.gaze) return null;
  const x = D.gaze.x[f], y = D.gaze.y[f];
  return x === null || y === null ? null : [x * S, y * S];
}

function drawGaze(i) {
  const trail = [];
  for (let j = Math.max(0, i - 8); j <= i; j++) { const g = gazeAt(D.shown[j]); if (g) trail.push(g); }
  vctx.lineCap = 'round';
  for (let k = 1; k < trail.length; k++) {
    vctx.strokeStyle = `rgba(0,229,255,${0.15 + 0.6 * k / trail.length})`; vctx.lineWidth = 2;
    vctx.beginPath(); vctx.moveTo(...trail[k - 1]); vctx.lineTo(...trail[k]); vctx.stroke();
  }
  const g = gazeAt(D.shown[i]);
  if (!g) return;
  const r = Math.max(6, D.sigma_px * S);
  for (const [w, c] of [[5, 'rgba(0,0,0,.55)'], [2, '#00e5ff']]) {
    vctx.lineWidth = w; vctx.strokeStyle = c;
    vctx.beginPath(); vctx.arc(g[0], g[1], r, 0, 2 * Math.PI); vctx.stroke();
    vctx.beginPath(); vctx.moveTo(g[0] - r * 0.45, g[1]); vctx.lineTo(g[0] + r * 0.45, g[1]);
    vctx.moveTo(g[0], g[1] - r * 0.45); vctx.lineTo(g[0], g[1] + r * 0.45); vctx.stroke();
  }
}

const SERIES = [
  ['steer', '#1f6fd1', 0, false], ['exec_steer', '#1f6fd1', 0, true],
  ['gas', '#2e9e44', 0, false], ['brake', '#d6362e', 0, false], ['speed', '#7b4bc4', 1, false],
];
const PAD = {l: 46, r: 12, t: 10, b: 24}, GAP = 26;

function panels(w, h) {
  const inner = h - PAD.t - PAD.b - GAP, top = Math.round(inner * 0.6);
  return [{y0: PAD.t, y1: PAD.t + top}, {y0: PAD.t + top + GAP, y1: h - PAD.b}];
}

function drawTraces(i) {
  const dpr = window.devicePixelRatio || 1, w = traces.clientWidth, h = traces.clientHeight;
  if (traces.width !== Math.round(w * dpr)) { traces.width = Math.round(w * dpr); traces.height = Math.round(h * dpr); }
  tctx.setTransform(dpr, 0, 0, dpr, 0, 0); tctx.clearRect(0, 0, w, h);
  const t = D.t, tmax = Math.max(t[t.length - 1], 1e-9), P = panels(w, h);
  const speeds = (D.traces.speed || []).filter(v => v !== null);
  const vmax = Math.max(1, ...speeds) * 1.08;
  const ranges = [[-1.05, 1.05], [0, vmax]];
  const X = s => PAD.l + (w - PAD.l - PAD.r) * s / tmax;
  const Y = (p, v) => P[p].y1 - (P[p].y1 - P[p].y0) * (v - ranges[p][0]) / (ranges[p][1] - ranges[p][0]);
  tctx.font = '11px system-ui, sans-serif'; tctx.textBaseline = 'middle';
  const unit = 10 ** Math.floor(Math.log10(vmax / 3)), m = vmax / 3 / unit;
  const vstep = unit * (m >= 5 ? 5 : m >= 2 ? 2 : 1), vticks = [];
  for (let v = 0; v < vmax; v += vstep) vticks.push(+v.toFixed(6));
  const ticks = [[-1, -0.5, 0, 0.5, 1], vticks];
  P.forEach((_, p) => {
    tctx.fillStyle = '#fafbfc'; tctx.fillRect(PAD.l, P[p].y0, w - PAD.l - PAD.r, P[p].y1 - P[p].y0);
    for (const v of ticks[p]) {
      tctx.strokeStyle = v === 0 && p === 0 ? '#c3c9d0' : '#e8ebef'; tctx.lineWidth = 1;
      tctx.beginPath(); tctx.moveTo(PAD.l, Y(p, v)); tctx.lineTo(w - PAD.r, Y(p, v)); tctx.stroke();
      tctx.fillStyle = '#66707c'; tctx.textAlign = 'right'; tctx.fillText(String(v), PAD.l - 6, Y(p, v));
    }
  });
  tctx.save(); tctx.translate(12, (P[0].y0 + P[0].y1) / 2); tctx.rotate(-Math.PI / 2);
  tctx.textAlign = 'center'; tctx.fillText('action', 0, 0); tctx.restore();
  tctx.save(); tctx.translate(12, (P[1].y0 + P[1].y1) / 2); tctx.rotate(-Math.PI / 2);
  tctx.textAlign = 'center'; tctx.fillText('speed', 0, 0); tctx.restore();
  tctx.textAlign = 'center'; tctx.textBaseline = 'top'; tctx.fillStyle = '#66707c';
  const step = tmax > 20 ? 5 : tmax > 8 ? 2 : tmax > 3 ? 1 : 0.5;
  for (let s = 0; s <= tmax + 1e-9; s += step) tctx.fillText(`${+s.toFixed(1)} s`, X(s), h - PAD.b + 6);
  let ink = 0;
  for (const [name, color, p, dashed] of SERIES) {
    const v = D.traces[name];
    if (!v) continue;
    tctx.strokeStyle = color; tctx.lineWidth = dashed ? 1.2 : 1.6; tctx.globalAlpha = dashed ? 0.6 : 1;
    tctx.setLineDash(dashed ? [4, 3] : []); tctx.beginPath();
    let pen = false;
    for (let k = 0; k < v.length; k++) {
      if (v[k] === null) { pen = false; continue; }
      const px = X(t[k]), py = Y(p, Math.max(ranges[p][0], Math.min(ranges[p][1], v[k])));
      if (pen) tctx.lineTo(px, py); else tctx.moveTo(px, py);
      pen = true; ink++;
    }
    tctx.stroke(); tctx.setLineDash([]); tctx.globalAlpha = 1;
  }
  if (status.dataset.tracePixels === '0') {  // once: coloured ink of the series lines alone
    const p = tctx.getImageData(0, 0, traces.width, traces.height).data;
    let n = 0;
    for (let k = 0; k < p.length; k += 4) {
      if (Math.max(p[k], p[k + 1], p[k + 2]) - Math.min(p[k], p[k + 1], p[k + 2]) > 60) n++;
    }
    status.dataset.tracePixels = n;
  }
  if (D.gaze) {  // where the frames have a gaze point: a strip under the action panel
    const y = P[0].y1 + 6;
    for (let k = 0; k < t.length; k++) {
      const x0 = X(t[k]), x1 = k + 1 < t.length ? X(t[k + 1]) : w - PAD.r;
      tctx.fillStyle = D.gaze.x[k] === null ? '#e3e6ea' : '#00b8d4';
      tctx.fillRect(x0, y, Math.max(1, x1 - x0 + 0.5), 4);
    }
  }
  const cx = X(t[D.shown[i]]);
  tctx.strokeStyle = '#1d232b'; tctx.lineWidth = 1.5;
  tctx.beginPath(); tctx.moveTo(cx, PAD.t - 4); tctx.lineTo(cx, h - PAD.b + 2); tctx.stroke();
  status.dataset.traces = SERIES.filter(s => D.traces[s[0]]).length;
  status.dataset.tracePoints = ink;
}

function show(i) {
  pos = Math.max(0, Math.min(N - 1, i)); slider.value = pos;
  vctx.imageSmoothingEnabled = false;
  vctx.drawImage(frames[pos], 0, 0, W * S, H * S);
  if (maps && showMap.checked) drawMap(pos);
  if (showGaze.checked) drawGaze(pos);
  const f = D.shown[pos];
  readout.textContent = `frame ${f} / ${D.length - 1} · ${D.t[f].toFixed(2)} s`;
  const fmt = (k, d) => (D.traces[k] && D.traces[k][f] !== null ? D.traces[k][f].toFixed(d) : '–');
  const g = gazeAt(f);
  values.innerHTML = `steer <b>${fmt('steer', 2)}</b> · gas <b>${fmt('gas', 2)}</b> · ` +
    `brake <b>${fmt('brake', 2)}</b> · speed <b>${fmt('speed', 1)}</b>` +
    (D.gaze ? ` · gaze <b>${g ? `(${D.gaze.x[f].toFixed(1)}, ${D.gaze.y[f].toFixed(1)})` : 'none'}</b>` : '');
  drawTraces(pos);
}

function tick(now) {
  if (!playing) return;
  if (last !== null) {
    carry += (now - last) / 1000 * D.fps * Number(speedSel.value) / D.stride;
    const n = Math.floor(carry); carry -= n;
    if (n) show(pos + n >= N ? 0 : pos + n);
  }
  last = now; requestAnimationFrame(tick);
}

function setPlaying(on) {
  playing = on; play.textContent = on ? '❚❚ Pause' : '▶ Play'; last = null; carry = 0;
  if (on) requestAnimationFrame(tick);
}

play.addEventListener('click', () => setPlaying(!playing));
slider.addEventListener('input', () => { setPlaying(false); show(Number(slider.value)); });
showGaze.addEventListener('change', () => show(pos));
showMap.addEventListener('change', () => show(pos));
window.addEventListener('resize', () => drawTraces(pos));
window.addEventListener('keydown', e => {
  if (e.target.tagName === 'SELECT') return;
  if (e.key === ' ') { e.preventDefault(); setPlaying(!playing); }
  if (e.key === 'ArrowRight') { setPlaying(false); show(pos + 1); }
  if (e.key === 'ArrowLeft') { setPlaying(false); show(pos - 1); }
});
function seek(e) {
  const r = traces.getBoundingClientRect(), tmax = D.t[D.t.length - 1] || 1;
  const s = (e.clientX - r.left - PAD.l) / (r.width - PAD.l - PAD.r) * tmax;
  let best = 0;
  for (let k = 0; k < N; k++) if (Math.abs(D.t[D.shown[k]] - s) < Math.abs(D.t[D.shown[best]] - s)) best = k;
  setPlaying(false); show(best);
}
traces.addEventListener('mousedown', e => { seek(e); traces.onmousemove = seek; });
window.addEventListener('mouseup', () => { traces.onmousemove = null; });

function start() {
  const want = Number((location.hash.match(/frame=(\d+)/) || [])[1] || 0);
  let start = 0;
  while (start + 1 < N && D.shown[start + 1] <= want) start++;
  show(start);
  const px = vctx.getImageData(0, 0, view.width, view.height).data, seen = new Set();
  for (let k = 0; k < px.length && seen.size < 2; k += 4 * 97) seen.add(px[k] << 16 | px[k + 1] << 8 | px[k + 2]);
  status.dataset.canvasNonblank = seen.size > 1 ? '1' : '0';
  status.dataset.ready = '1';
}
// Images made before the load event hold it back, so at 'load' every frame is decoded
// and the first drawing happens synchronously (headless --dump-dom reads the DOM then).
const images = [...frames, ...(maps || [])];
window.addEventListener('load', () => {
  if (images.every(im => im.complete && im.naturalWidth)) start();
  else Promise.all(images.map(im => im.decode())).then(start)
    .catch(err => viewerFail('frames did not decode: ' + err));
});
})();
