// The report's motion viewer: reads the embedded .glb files (the subset of glTF 2.0 that
// tpgp writes: triangle meshes, morph targets, node TRS, linear and step animation
// samplers) and draws them on a 2-D canvas (flat-shaded triangles, back to front), so the
// page needs no WebGL and no third-party code. Drag to turn, wheel to zoom.
(function () {
  'use strict';
  const $ = (id) => document.getElementById(id);
  const canvas = $('viewer');
  const ctx = canvas.getContext('2d');
  const blobs = Array.from(document.querySelectorAll('script.motion'));
  if (!blobs.length) return;

  function decode(b64) {
    const s = atob(b64.trim());
    const u = new Uint8Array(s.length);
    for (let i = 0; i < s.length; i++) u[i] = s.charCodeAt(i);
    return u.buffer;
  }

  function parseGlb(buf) {
    const dv = new DataView(buf);
    if (dv.getUint32(0, true) !== 0x46546c67) throw new Error('not a binary glTF file');
    let off = 12, json = null, bin = 0;
    while (off + 8 <= dv.byteLength) {
      const len = dv.getUint32(off, true), type = dv.getUint32(off + 4, true);
      if (type === 0x4e4f534a) json = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, off + 8, len)));
      else if (type === 0x004e4942) bin = off + 8;
      off += 8 + len;
    }
    if (!json) throw new Error('no JSON chunk');
    return { json, buf, bin };
  }

  function accessor(g, i) {
    const a = g.json.accessors[i], v = g.json.bufferViews[a.bufferView];
    const width = { SCALAR: 1, VEC2: 2, VEC3: 3, VEC4: 4 }[a.type];
    const start = g.bin + (v.byteOffset || 0) + (a.byteOffset || 0), n = a.count * width;
    const T = { 5126: Float32Array, 5125: Uint32Array, 5123: Uint16Array, 5121: Uint8Array }[a.componentType];
    if (!T) throw new Error('unsupported accessor component type ' + a.componentType);
    return new T(g.buf.slice(start, start + n * T.BYTES_PER_ELEMENT));
  }

  // Row-major 4x4 matrices.
  const I = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1];
  function mul(a, b) {
    const c = new Array(16).fill(0);
    for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) for (let k = 0; k < 4; k++) c[i * 4 + j] += a[i * 4 + k] * b[k * 4 + j];
    return c;
  }
  function trs(t, r, s) {
    const [x, y, z, w] = r;
    const R = [
      1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
      2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
      2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ];
    return [R[0] * s[0], R[1] * s[1], R[2] * s[2], t[0], R[3] * s[0], R[4] * s[1], R[5] * s[2], t[1],
      R[6] * s[0], R[7] * s[1], R[8] * s[2], t[2], 0, 0, 0, 1];
  }
  function nodeTrs(n) {
    if (n.matrix) { const m = n.matrix; return [m[0], m[4], m[8], m[12], m[1], m[5], m[9], m[13], m[2], m[6], m[10], m[14], 0, 0, 0, 1]; }
    return trs(n.translation || [0, 0, 0], n.rotation || [0, 0, 0, 1], n.scale || [1, 1, 1]);
  }

  function build(g) {
    const J = g.json, items = [], tracks = [];
    const visit = (ni, parent, depth) => {
      const n = J.nodes[ni];
      if (depth === 1 && n.name) tracks.push(n.name);
      if (n.mesh !== undefined) {
        const mesh = J.meshes[n.mesh], p = mesh.primitives[0];
        const mat = p.material !== undefined ? J.materials[p.material] : {};
        items.push({
          node: ni, parent,
          t: n.translation || [0, 0, 0], r: n.rotation || [0, 0, 0, 1], s: n.scale || [1, 1, 1],
          pos: accessor(g, p.attributes.POSITION),
          idx: p.indices !== undefined ? accessor(g, p.indices) : null,
          targets: (p.targets || []).map((t) => accessor(g, t.POSITION)),
          weights: n.weights || mesh.weights || [],
          color: ((mat.pbrMetallicRoughness || {}).baseColorFactor) || [0.8, 0.8, 0.8, 1],
        });
      }
      const world = mul(parent, nodeTrs(n));
      (n.children || []).forEach((c) => visit(c, world, depth + 1));
    };
    (J.scenes[J.scene || 0].nodes).forEach((n) => visit(n, I, 0));
    const chans = [];
    let duration = 0;
    const anim = (J.animations || [])[0];
    if (anim) for (const ch of anim.channels) {
      const smp = anim.samplers[ch.sampler];
      const input = accessor(g, smp.input), output = accessor(g, smp.output);
      duration = Math.max(duration, input[input.length - 1]);
      chans.push({ node: ch.target.node, path: ch.target.path, input, output, step: smp.interpolation === 'STEP' });
    }
    const frames = chans.length ? chans[0].input.length : 1;
    return { items, chans, duration, frames, tracks };
  }

  function sample(ch, t) {
    const x = ch.input, n = x.length, w = ch.output.length / n;
    let k = 0;
    while (k + 1 < n && x[k + 1] <= t) k++;
    const out = new Array(w);
    if (ch.step || k + 1 >= n) { for (let i = 0; i < w; i++) out[i] = ch.output[k * w + i]; return out; }
    const u = (t - x[k]) / (x[k + 1] - x[k]);
    for (let i = 0; i < w; i++) out[i] = (1 - u) * ch.output[k * w + i] + u * ch.output[(k + 1) * w + i];
    return out;
  }

  // World-space triangles of every visible mesh at time t.
  function pose(sc, t) {
    const tris = [];
    for (const it of sc.items) {
      let s = it.s, weights = it.weights;
      for (const ch of sc.chans) if (ch.node === it.node) {
        if (ch.path === 'scale') s = sample(ch, t);
        else if (ch.path === 'weights') weights = sample(ch, t);
      }
      if (s[0] === 0 && s[1] === 0 && s[2] === 0) continue;
      const m = mul(it.parent, trs(it.t, it.r, s));
      const p = Float64Array.from(it.pos);
      weights.forEach((wt, j) => {
        if (!wt) return;
        const d = it.targets[j];
        for (let i = 0; i < p.length; i++) p[i] += wt * d[i];
      });
      const nv = p.length / 3, wp = new Float64Array(p.length);
      for (let v = 0; v < nv; v++) for (let r = 0; r < 3; r++)
        wp[v * 3 + r] = m[r * 4] * p[v * 3] + m[r * 4 + 1] * p[v * 3 + 1] + m[r * 4 + 2] * p[v * 3 + 2] + m[r * 4 + 3];
      const idx = it.idx || Uint32Array.from({ length: nv }, (_, i) => i);
      for (let f = 0; f + 2 < idx.length; f += 3) tris.push([wp, idx[f], idx[f + 1], idx[f + 2], it.color]);
    }
    return tris;
  }

  const view = { yaw: 0.35, pitch: 0.4, zoom: 1.4, centre: [0, 0, 0], radius: 1 };
  let scene = null, time = 0, playing = true, last = null;

  function frameCamera() {
    const tris = pose(scene, 0);
    const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (const [p, a, b, c] of tris) for (const v of [a, b, c]) for (let k = 0; k < 3; k++) {
      lo[k] = Math.min(lo[k], p[v * 3 + k]); hi[k] = Math.max(hi[k], p[v * 3 + k]);
    }
    view.centre = [0, 1, 2].map((k) => 0.5 * (lo[k] + hi[k]));
    view.radius = 0.5 * Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) || 1;
  }

  function draw() {
    const W = canvas.width, H = canvas.height;
    ctx.fillStyle = '#f4f5f7';
    ctx.fillRect(0, 0, W, H);
    const cy = Math.cos(view.yaw), sy = Math.sin(view.yaw), cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
    // Looking along fwd (down by the pitch), x to the right, y up on screen.
    const right = [cy, 0, -sy], fwd = [-sy * cp, -sp, -cy * cp];
    const up = [right[1] * fwd[2] - right[2] * fwd[1], right[2] * fwd[0] - right[0] * fwd[2], right[0] * fwd[1] - right[1] * fwd[0]];
    const scale = (view.zoom * Math.min(W, H)) / (2.1 * view.radius);
    const light = [0.3, 0.8, 0.5], ln = Math.hypot(...light);
    const out = [];
    for (const [p, a, b, c, col] of pose(scene, time)) {
      const q = [a, b, c].map((v) => {
        const d = [p[v * 3] - view.centre[0], p[v * 3 + 1] - view.centre[1], p[v * 3 + 2] - view.centre[2]];
        return [d[0] * right[0] + d[1] * right[1] + d[2] * right[2], d[0] * up[0] + d[1] * up[1] + d[2] * up[2],
          d[0] * fwd[0] + d[1] * fwd[1] + d[2] * fwd[2], d];
      });
      const e1 = [0, 1, 2].map((k) => q[1][3][k] - q[0][3][k]), e2 = [0, 1, 2].map((k) => q[2][3][k] - q[0][3][k]);
      const n = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
      const nl = Math.hypot(...n) || 1;
      const shade = 0.35 + 0.65 * Math.abs((n[0] * light[0] + n[1] * light[1] + n[2] * light[2]) / (nl * ln));
      out.push([(q[0][2] + q[1][2] + q[2][2]) / 3, q, col, shade]);
    }
    out.sort((x, y) => y[0] - x[0]); // far to near
    for (const [, q, col, shade] of out) {
      const rgb = `rgb(${[0, 1, 2].map((k) => Math.round(255 * Math.min(1, col[k] * shade))).join(',')})`;
      ctx.fillStyle = rgb; ctx.strokeStyle = rgb; ctx.lineWidth = 0.6;
      ctx.beginPath();
      q.forEach(([x, y], i) => (i ? ctx.lineTo : ctx.moveTo).call(ctx, W / 2 + scale * x, H / 2 - scale * y));
      ctx.closePath(); ctx.fill(); ctx.stroke();
    }
    const k = scene.duration > 0 ? Math.round((time / scene.duration) * (scene.frames - 1)) : 0;
    $('frame').textContent = `frame ${k + 1} / ${scene.frames} · ${time.toFixed(2)} s`;
    $('scrub').value = scene.duration > 0 ? Math.round((1000 * time) / scene.duration) : 0;
    canvas.dataset.triangles = String(out.length);
    document.body.dataset.viewer = 'ready';
  }

  function load(i) {
    const el = blobs[i];
    scene = build(parseGlb(decode(el.textContent)));
    $('tracks').textContent = scene.tracks.join('  |  ');
    time = 0;
    frameCamera();
    draw();
  }

  function tick(now) {
    if (playing && scene && scene.duration > 0) {
      if (last !== null) time += ((now - last) / 1000) * Number($('speed').value);
      if (time > scene.duration + 0.5) time = 0;
      draw();
    }
    last = now;
    requestAnimationFrame(tick);
  }

  const pick = $('pick');
  blobs.forEach((b, i) => { const o = document.createElement('option'); o.value = i; o.textContent = b.dataset.name; pick.appendChild(o); });
  pick.onchange = () => load(Number(pick.value));
  $('play').onclick = () => { playing = !playing; $('play').textContent = playing ? 'pause' : 'play'; };
  $('scrub').oninput = (e) => {
    playing = false; $('play').textContent = 'play';
    time = (Number(e.target.value) / 1000) * scene.duration; draw();
  };
  let drag = null;
  canvas.onpointerdown = (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); };
  canvas.onpointerup = () => { drag = null; };
  canvas.onpointermove = (e) => {
    if (!drag) return;
    view.yaw += (e.clientX - drag[0]) * 0.01;
    view.pitch = Math.max(-1.5, Math.min(1.5, view.pitch + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY];
    draw();
  };
  canvas.onwheel = (e) => { e.preventDefault(); view.zoom *= e.deltaY < 0 ? 1.1 : 1 / 1.1; draw(); };
  // Links and tests: #m=INDEX picks a motion, #t=SECONDS shows that time, paused. By
  // default the first plan that is not the straight line alone.
  const hm = /m=([0-9]+)/.exec(location.hash), ht = /t=([0-9.]+)/.exec(location.hash);
  let first = blobs.findIndex((b) => !/, linear$/.test(b.dataset.name));
  if (hm && Number(hm[1]) < blobs.length) first = Number(hm[1]);
  pick.value = String(Math.max(0, first));
  load(Math.max(0, first));
  if (ht) { playing = false; $('play').textContent = 'play'; time = Math.min(Number(ht[1]), scene.duration); draw(); }
  requestAnimationFrame(tick);
})();
