/* The sweep viewer: one time cursor drives the midsagittal coils (with trails), the six
   parameter tracks with segments and target frames, the reference rigidity trace and the
   video frame with the lip corners. Plain canvas code, no library. Each sweep's data is a
   script file (data/<sweep>.js) inserted on demand: it calls MassyViewer.receive(name, doc).
   Pages opened from file:// may not fetch local files (Chromium), but may load scripts. */
(function () {
  'use strict';

  var INDEX = window.MASSY_VIEWER_INDEX || {sweeps: [], pattern_order: [], parameters: []};
  var ROLE_COLOURS = {
    nose: '#7f7f7f', upper_incisor: '#000000', upper_lip: '#d62728', lower_lip: '#ff7f0e',
    jaw: '#8c564b', tongue_tip: '#2ca02c', tongue_blade: '#17becf', tongue_dorsum: '#1f77b4',
    velum: '#9467bd', lower_incisor: '#bcbd22'
  };
  var KIND_FILL = {C: 'rgba(31,119,180,0.10)', V: 'rgba(255,127,14,0.12)',
    pause: 'rgba(127,127,127,0.12)'};
  var TRAIL_S = 0.5;
  // CPU-backed canvases: the views copy off-screen layers on every cursor move, which a
  // GPU-backed canvas (or its software emulation, e.g. headless) makes ten times slower
  var CTX = {willReadFrequently: true};

  var V = window.MassyViewer = {
    cache: {}, wanted: null, doc: null, i: 0, t: 0, playing: false, ready: false,
    openedMs: null, loads: 0, errors: []
  };

  function $(id) { return document.getElementById(id); }
  function finite(v) { return typeof v === 'number' && isFinite(v); }
  function clamp(v, a, b) { return Math.max(a, Math.min(b, v)); }

  // ------------------------------------------------------------------------------------------
  // picker

  function statusOf(e) {
    if (e.status === 'rejected') return 'rejected';
    if (e.lipwidth) return 'nolip';
    return e.status;
  }

  function buildPicker() {
    var pat = $('f-pattern');
    INDEX.pattern_order.forEach(function (p) {
      var o = document.createElement('option');
      o.value = p; o.textContent = p; pat.appendChild(o);
    });
    var seen = {}, dl = $('utterances');
    INDEX.sweeps.forEach(function (e) {
      if (e.utterance && !seen[e.utterance]) {
        seen[e.utterance] = 1;
        var o = document.createElement('option'); o.value = e.utterance; dl.appendChild(o);
      }
    });
    ['f-pattern', 'f-status'].forEach(function (id) {
      $(id).addEventListener('change', function () { filter(); this.blur(); });
    });
    $('f-utterance').addEventListener('input', filter);
    $('sweep').addEventListener('change', function () { load(this.value); this.blur(); });
    $('prev').addEventListener('click', function () { step(-1); this.blur(); });
    $('next').addEventListener('click', function () { step(1); this.blur(); });
  }

  function filtered() {
    var p = $('f-pattern').value, s = $('f-status').value;
    // "papa" finds "p a p a": phones are space separated, typed ones need not be
    var squash = function (x) { return (x || '').toLowerCase().replace(/\s+/g, ''); };
    var u = squash($('f-utterance').value);
    return INDEX.sweeps.filter(function (e) {
      return (!p || e.pattern === p) && (!s || statusOf(e) === s) &&
        (!u || squash(e.utterance).indexOf(u) >= 0 || squash(e.name).indexOf(u) >= 0);
    });
  }

  function filter() {
    var list = filtered(), sel = $('sweep'), keep = V.wanted;
    sel.innerHTML = '';
    list.forEach(function (e) {
      var o = document.createElement('option');
      o.value = e.name;
      o.textContent = e.name + '  ' + (e.pattern || e.kind) +
        (e.status === 'rejected' ? '  [rejected: ' + e.stage + ']' :
         e.lipwidth ? '  [no lip width]' : '');
      sel.appendChild(o);
    });
    $('count').textContent = list.length + ' of ' + INDEX.sweeps.length + ' sweeps';
    if (!list.length) { $('banner').textContent = 'no sweep matches'; return; }
    if (list.some(function (e) { return e.name === keep; })) sel.value = keep;
    else load(list[0].name);
  }

  function step(d) {
    var sel = $('sweep'), k = sel.selectedIndex + d;
    if (k >= 0 && k < sel.options.length) { sel.selectedIndex = k; load(sel.value); }
  }

  // ------------------------------------------------------------------------------------------
  // loading a sweep's data file on demand

  function entry(name) {
    for (var k = 0; k < INDEX.sweeps.length; k++) if (INDEX.sweeps[k].name === name) return INDEX.sweeps[k];
    return null;
  }

  function load(name) {
    var e = entry(name);
    if (!e) return;
    V.wanted = name;
    if ($('sweep').value !== name) $('sweep').value = name;
    stop();
    if (V.cache[name]) { show(V.cache[name]); return; }
    $('banner').className = 'banner note';
    $('banner').textContent = 'loading ' + name + '…';
    var s = document.createElement('script');
    s.src = e.file.split('/').map(encodeURIComponent).join('/');
    s.async = true;
    s.onerror = function () {
      V.errors.push('data file ' + e.file + ' not found');
      if (V.wanted === name) {
        $('banner').className = 'banner rejected';
        $('banner').textContent = name + ': data file ' + e.file + ' could not be loaded';
      }
    };
    s.onload = function () { s.parentNode && s.parentNode.removeChild(s); };
    document.head.appendChild(s);
  }

  V.receive = function (name, doc) {
    if (!V.receivedMs) V.receivedMs = performance.now();
    V.cache[name] = doc;
    V.loads += 1;
    if (V.wanted === name) show(doc);
  };

  // ------------------------------------------------------------------------------------------
  // one sweep: its time base, static layers, then the cursor

  function timeBase(doc) {
    if (doc.ema && doc.ema.n > 0) {
      return {t0: doc.ema.t0_s, dt: doc.ema.dt_s, n: doc.ema.n};
    }
    if (doc.video && doc.video.n > 0) {
      var ft = doc.video.frame_t_s;
      return {t0: ft[0], dt: 1 / doc.video.fps, n: doc.video.n};
    }
    return null;
  }

  function show(doc) {
    V.doc = doc;
    V.tb = timeBase(doc);
    var b = $('banner'), lines = [];
    if (doc.status === 'rejected') {
      b.className = 'banner rejected';
      lines.push('Rejected at ' + doc.stage + ': ' + doc.reason);
    } else if (doc.status !== 'ok') {
      b.className = 'banner rejected';
      lines.push('Incomplete (' + doc.stage + '): ' + doc.reason);
    } else {
      b.className = doc.notes.length ? 'banner note' : 'banner ok';
      lines.push(doc.name + ': ' + (doc.pattern || doc.kind) + (doc.utterance ? ', "' + doc.utterance + '"' : ''));
    }
    doc.notes.forEach(function (n) { lines.push(n); });
    b.textContent = lines.join(' — ');
    // the frame atlas decodes while the coils and tracks are drawn
    var waiting = doc.video && !doc._img;
    if (waiting) prepareImage(doc, function () { if (V.shown === doc.name) { drawAll(); shown(doc); } });
    buildStatic(doc);
    // the cursor keeps its sample: repetitions of a pattern compare at the same moment
    setIndex(V.tb ? Math.min(V.i, V.tb.n - 1) : 0, true);
    V.shown = doc.name;
    if (!waiting) shown(doc);
  }

  function shown(doc) {
    V.drawn = doc.name;
    if (!V.ready) {
      V.ready = true;
      V.openedMs = performance.now();
    }
  }

  function prepareImage(doc, done) {
    var img = new Image();
    img.onload = function () { doc._img = img; done(); };
    img.onerror = function () {
      V.errors.push('frame atlas of ' + doc.name + ' could not be decoded');
      doc.video = null; done();
    };
    img.src = doc.video.atlas;
  }

  // ------------------------------------------------------------------------------------------
  // coils

  function coilLimits(doc) {
    var x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    doc.ema.x_mm.forEach(function (xs, c) {
      var ys = doc.ema.y_mm[c];
      for (var k = 0; k < xs.length; k++) {
        if (finite(xs[k]) && finite(ys[k])) {
          x0 = Math.min(x0, xs[k]); x1 = Math.max(x1, xs[k]);
          y0 = Math.min(y0, ys[k]); y1 = Math.max(y1, ys[k]);
        }
      }
    });
    if (!isFinite(x0)) return null;
    return {x0: x0 - 6, x1: x1 + 6, y0: y0 - 6, y1: y1 + 6};
  }

  function coilMapper(cv, lim) {
    var m = {l: 42, r: 44, t: 22, b: 30};  // right: room for the labels
    var w = cv.width - m.l - m.r, h = cv.height - m.t - m.b;
    var s = Math.min(w / (lim.x1 - lim.x0), h / (lim.y1 - lim.y0));
    var ox = m.l + (w - s * (lim.x1 - lim.x0)) / 2, oy = m.t + (h - s * (lim.y1 - lim.y0)) / 2;
    return {
      s: s, box: [ox, oy, s * (lim.x1 - lim.x0), s * (lim.y1 - lim.y0)],
      x: function (v) { return ox + (v - lim.x0) * s; },
      y: function (v) { return oy + (lim.y1 - v) * s; }
    };
  }

  function niceTicks(lo, hi, n) {
    var span = hi - lo;
    if (!(span > 0)) return [lo];
    var raw = span / n, mag = Math.pow(10, Math.floor(Math.log10(raw)));
    var st = [1, 2, 5, 10].map(function (f) { return f * mag; }).filter(function (v) { return v >= raw; })[0];
    var out = [];
    for (var v = Math.ceil(lo / st) * st; v <= hi + 1e-9 * span; v += st) out.push(+v.toFixed(10));
    return out;
  }

  function fmtTick(v) { return Math.abs(v) >= 100 || v === Math.round(v) ? String(Math.round(v)) : v.toPrecision(3).replace(/\.?0+$/, ''); }

  function staticCoils(doc) {
    var cv = document.createElement('canvas');
    cv.width = $('coils').width; cv.height = $('coils').height;
    var g = cv.getContext('2d', CTX);
    g.fillStyle = '#fff'; g.fillRect(0, 0, cv.width, cv.height);
    g.font = '12px sans-serif'; g.fillStyle = '#222';
    g.fillText('coils after head correction (midsagittal, mm)', 42, 14);
    if (!doc.ema) {
      g.fillStyle = '#b00';
      g.fillText('no head-corrected sweep', 60, cv.height / 2);
      return {canvas: cv, map: null};
    }
    var lim = coilLimits(doc);
    if (!lim) { g.fillStyle = '#b00'; g.fillText('no valid coil sample', 60, cv.height / 2); return {canvas: cv, map: null}; }
    var M = coilMapper(cv, lim);
    g.strokeStyle = '#eee'; g.fillStyle = '#666'; g.font = '10px sans-serif'; g.lineWidth = 1;
    niceTicks(lim.x0, lim.x1, 8).forEach(function (v) {
      var x = M.x(v); g.beginPath(); g.moveTo(x, M.box[1]); g.lineTo(x, M.box[1] + M.box[3]); g.stroke();
      g.fillText(fmtTick(v), x - 8, M.box[1] + M.box[3] + 12);
    });
    niceTicks(lim.y0, lim.y1, 8).forEach(function (v) {
      var y = M.y(v); g.beginPath(); g.moveTo(M.box[0], y); g.lineTo(M.box[0] + M.box[2], y); g.stroke();
      g.fillText(fmtTick(v), M.box[0] - 26, y + 3);
    });
    g.strokeStyle = '#999'; g.strokeRect(M.box[0], M.box[1], M.box[2], M.box[3]);
    g.fillStyle = '#444';
    g.fillText('x anterior →', M.box[0] + M.box[2] - 70, cv.height - 4);
    // the whole path of every coil, faint: where the trail is heading
    doc.ema.x_mm.forEach(function (xs, c) {
      var ys = doc.ema.y_mm[c], col = ROLE_COLOURS[doc.ema.coils[c].role] || '#9467bd';
      g.strokeStyle = col; g.globalAlpha = 0.18; g.lineWidth = 1;
      polyline(g, xs, ys, 0, xs.length - 1, M);
      g.globalAlpha = 1;
    });
    return {canvas: cv, map: M};
  }

  function polyline(g, xs, ys, a, b, M) {
    var pen = false;
    g.beginPath();
    for (var k = a; k <= b; k++) {
      if (finite(xs[k]) && finite(ys[k])) {
        if (pen) g.lineTo(M.x(xs[k]), M.y(ys[k])); else g.moveTo(M.x(xs[k]), M.y(ys[k]));
        pen = true;
      } else pen = false;
    }
    g.stroke();
  }

  function drawCoils(i) {
    var doc = V.doc, cv = $('coils'), g = cv.getContext('2d', CTX);
    g.drawImage(V.layers.coils.canvas, 0, 0);
    var M = V.layers.coils.map;
    if (!M) return;
    var n = Math.max(1, Math.round(TRAIL_S / doc.ema.dt_s));
    doc.ema.x_mm.forEach(function (xs, c) {
      var ys = doc.ema.y_mm[c], role = doc.ema.coils[c].role;
      var col = ROLE_COLOURS[role] || '#9467bd';
      g.strokeStyle = col; g.lineWidth = 2;
      var a = Math.max(0, i - n), parts = 4;  // the trail fades towards its old end
      for (var p = 0; p < parts; p++) {
        var s0 = a + Math.floor((i - a) * p / parts), s1 = a + Math.floor((i - a) * (p + 1) / parts);
        if (s1 <= s0) continue;
        g.globalAlpha = 0.25 + 0.75 * (p + 1) / parts;
        polyline(g, xs, ys, s0, s1, M);
      }
      g.globalAlpha = 1;
      if (finite(xs[i]) && finite(ys[i])) {
        var x = M.x(xs[i]), y = M.y(ys[i]);
        g.fillStyle = col;
        g.beginPath();
        if (role === 'nose' || role === 'upper_incisor') g.rect(x - 4, y - 4, 8, 8);
        else g.arc(x, y, 4.5, 0, 2 * Math.PI);
        g.fill();
        g.font = '10px sans-serif';
        g.fillText(role.replace(/_/g, ' '), x + 6, y - 5);
      }
    });
  }

  // ------------------------------------------------------------------------------------------
  // tracks: six parameters and the rigidity trace on one time axis

  var TM = {l: 96, r: 84, t: 20, b: 30};

  function trackRows(doc) {
    var rows = [];
    var names = INDEX.parameters.length ? INDEX.parameters : (doc.parameters ? doc.parameters.names : []);
    names.forEach(function (p) {
      var k = doc.parameters ? doc.parameters.names.indexOf(p) : -1;
      rows.push({name: p, units: k >= 0 ? doc.parameters.units[k] : '',
        values: k >= 0 ? doc.parameters.values[k] : null, param: true});
    });
    rows.push({name: 'rigidity', units: 'mm', values: doc.rigidity ? doc.rigidity.dev_mm : null,
      tol: doc.rigidity ? doc.rigidity.tolerance_mm : null});
    return rows;
  }

  function timeRange(doc) {
    var tb = V.tb;
    if (!tb) return [0, 1];
    var a = tb.t0, b = tb.t0 + (tb.n - 1) * tb.dt;
    return b > a ? [a, b] : [a, a + 1];
  }

  function staticTracks(doc) {
    var cv = document.createElement('canvas');
    cv.width = $('tracks').width; cv.height = $('tracks').height;
    var g = cv.getContext('2d', CTX);
    g.fillStyle = '#fff'; g.fillRect(0, 0, cv.width, cv.height);
    var rows = trackRows(doc), tr = timeRange(doc);
    var W = cv.width - TM.l - TM.r, H = (cv.height - TM.t - TM.b) / rows.length;
    var tx = function (t) { return TM.l + (t - tr[0]) / (tr[1] - tr[0]) * W; };
    // segments across all rows, phone labels on top
    g.font = '11px sans-serif';
    doc.segments.forEach(function (s) {
      var a = tx(Math.max(s.s, tr[0])), b = tx(Math.min(s.e, tr[1]));
      if (b <= a) return;
      g.fillStyle = KIND_FILL[s.kind] || 'rgba(0,0,0,0.04)';
      g.fillRect(a, TM.t, b - a, H * rows.length);
      g.strokeStyle = '#ccc'; g.beginPath(); g.moveTo(a, TM.t); g.lineTo(a, TM.t + H * rows.length); g.stroke();
      g.fillStyle = s.syllable === 3 ? '#000' : '#555';
      var lab = s.phone === '_' ? '' : s.phone;
      if (lab && b - a > 8) g.fillText(lab, (a + b) / 2 - g.measureText(lab).width / 2, TM.t - 6);
    });
    var yMaps = [];
    rows.forEach(function (r, k) {
      var y0 = TM.t + k * H, h = H - 8;
      g.strokeStyle = '#999'; g.strokeRect(TM.l, y0, W, h);
      g.fillStyle = '#222'; g.font = 'bold 11px sans-serif';
      g.fillText(r.name, 6, y0 + 14);
      g.font = '10px sans-serif'; g.fillStyle = '#666';
      if (r.units) g.fillText('(' + r.units + ')', 6, y0 + 27);
      var vals = r.values;
      if (!vals) {
        g.fillStyle = '#b00'; g.fillText('not available', TM.l + 8, y0 + h / 2);
        yMaps.push(null); return;
      }
      var lo = Infinity, hi = -Infinity;
      vals.forEach(function (v) { if (finite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); } });
      if (r.tol) { lo = Math.min(lo, -r.tol); hi = Math.max(hi, r.tol); }
      if (!isFinite(lo)) { g.fillStyle = '#b00'; g.fillText('no valid sample', TM.l + 8, y0 + h / 2); yMaps.push(null); return; }
      if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
      var pad = 0.06 * (hi - lo); lo -= pad; hi += pad;
      var ty = function (v) { return y0 + h - (v - lo) / (hi - lo) * h; };
      yMaps.push(ty);
      g.fillStyle = '#666';
      niceTicks(lo, hi, 3).forEach(function (v) {
        g.strokeStyle = '#eee'; g.beginPath(); g.moveTo(TM.l, ty(v)); g.lineTo(TM.l + W, ty(v)); g.stroke();
        g.fillText(fmtTick(v), TM.l - 4 - g.measureText(fmtTick(v)).width, ty(v) + 3);
      });
      if (r.tol) {
        g.strokeStyle = '#d62728'; g.setLineDash([4, 3]);
        [-r.tol, r.tol].forEach(function (v) { g.beginPath(); g.moveTo(TM.l, ty(v)); g.lineTo(TM.l + W, ty(v)); g.stroke(); });
        g.setLineDash([]);
        g.fillStyle = 'rgba(214,39,40,0.15)';
        (doc.rigidity.masked_s || []).forEach(function (m) { g.fillRect(tx(m[0]), y0, Math.max(1, tx(m[1]) - tx(m[0])), h); });
      }
      g.strokeStyle = r.param ? '#1f4e9c' : '#444'; g.lineWidth = 1.3;
      g.beginPath();
      var pen = false;
      for (var j = 0; j < vals.length; j++) {
        if (finite(vals[j])) {
          var x = tx(V.tb.t0 + j * V.tb.dt), y = ty(vals[j]);
          if (pen) g.lineTo(x, y); else g.moveTo(x, y);
          pen = true;
        } else pen = false;
      }
      g.stroke(); g.lineWidth = 1;
      if (r.param) {  // the chosen target frames of this parameter
        doc.targets.forEach(function (tg) {
          var t = tg.time_s[r.name], v = tg.value[r.name];
          if (!finite(t) || !finite(v)) return;
          var x = tx(t), y = ty(v);
          g.fillStyle = tg.role === 'C' ? '#1f77b4' : '#d62728';
          g.beginPath();
          if (tg.role === 'C') { g.moveTo(x, y - 6); g.lineTo(x - 5, y + 4); g.lineTo(x + 5, y + 4); g.closePath(); }
          else g.arc(x, y, 4.5, 0, 2 * Math.PI);
          g.fill();
          g.strokeStyle = '#000'; g.stroke();
        });
      }
    });
    // time axis
    var yb = TM.t + H * rows.length;
    g.fillStyle = '#444'; g.font = '10px sans-serif';
    niceTicks(tr[0], tr[1], 10).forEach(function (t) {
      g.strokeStyle = '#999'; g.beginPath(); g.moveTo(tx(t), yb - 8); g.lineTo(tx(t), yb - 4); g.stroke();
      g.fillText(fmtTick(t), tx(t) - 8, yb + 6);
    });
    g.fillText('EMA time (s)    ▲ consonant target   ● vowel target   shading: C / V / pause segments',
      TM.l, yb + 20);
    return {canvas: cv, rows: rows, tx: tx, yMaps: yMaps, H: H, W: W, tr: tr};
  }

  function drawTracks(i) {
    var cv = $('tracks'), g = cv.getContext('2d', CTX), L = V.layers.tracks;
    g.drawImage(L.canvas, 0, 0);
    if (!V.tb) return;
    var x = L.tx(V.t);
    g.strokeStyle = '#000'; g.lineWidth = 1;
    g.beginPath(); g.moveTo(x, TM.t); g.lineTo(x, TM.t + L.H * L.rows.length - 8); g.stroke();
    g.font = '11px ui-monospace, monospace';
    L.rows.forEach(function (r, k) {
      var ty = L.yMaps[k];
      if (!ty || !r.values || i >= r.values.length) return;
      var v = r.values[i];
      if (!finite(v)) return;
      g.fillStyle = '#000';
      g.beginPath(); g.arc(x, ty(v), 3, 0, 2 * Math.PI); g.fill();
      g.fillText(v.toPrecision(4), TM.l + L.W + 6, TM.t + k * L.H + 16);
    });
  }

  // ------------------------------------------------------------------------------------------
  // video

  function frameAt(t) {
    var vd = V.doc.video;
    if (!vd) return -1;
    var ft = vd.frame_t_s, lo = 0, hi = ft.length - 1;
    if (t < ft[0] - 0.5 / vd.fps || t > ft[hi] + 0.5 / vd.fps) return -1;
    while (hi - lo > 1) { var m = (lo + hi) >> 1; if (ft[m] <= t) lo = m; else hi = m; }
    return Math.abs(ft[hi] - t) < Math.abs(t - ft[lo]) ? hi : lo;
  }

  function drawVideo(t) {
    var cv = $('video'), g = cv.getContext('2d', CTX), vd = V.doc.video;
    g.fillStyle = '#333'; g.fillRect(0, 0, cv.width, cv.height);
    g.font = '12px sans-serif';
    if (!vd || !V.doc._img) {
      g.fillStyle = '#ddd';
      g.fillText(vd ? 'decoding the frames…' : 'no video for this sweep', 20, cv.height / 2);
      V.frame = -1; return;
    }
    var k = frameAt(t);
    V.frame = k;
    if (k < 0) {
      g.fillStyle = '#ddd';
      g.fillText('no frame at ' + t.toFixed(3) + ' s: the video covers ' + vd.frame_t_s[0].toFixed(3) +
        '-' + vd.frame_t_s[vd.n - 1].toFixed(3) + ' s', 20, cv.height / 2);
      return;
    }
    var cw = vd.cell[0], ch = vd.cell[1], sx = (k % vd.cols) * cw, sy = Math.floor(k / vd.cols) * ch;
    var s = Math.min(cv.width / cw, (cv.height - 20) / ch), dw = cw * s, dh = ch * s;
    var ox = (cv.width - dw) / 2, oy = 0;
    g.imageSmoothingEnabled = true;
    g.drawImage(V.doc._img, sx, sy, cw, ch, ox, oy, dw, dh);
    var c = vd.corners ? vd.corners[k] : null;
    if (c) {
      g.strokeStyle = '#00e5ff'; g.lineWidth = 1.5;
      g.beginPath(); g.moveTo(ox + c[0] * s, oy + c[1] * s); g.lineTo(ox + c[2] * s, oy + c[3] * s); g.stroke();
      g.strokeStyle = '#ffeb3b'; g.lineWidth = 2.5;
      [[c[0], c[1]], [c[2], c[3]]].forEach(function (p) {
        var x = ox + p[0] * s, y = oy + p[1] * s;
        g.beginPath(); g.moveTo(x - 8, y); g.lineTo(x + 8, y); g.moveTo(x, y - 8); g.lineTo(x, y + 8); g.stroke();
      });
      g.lineWidth = 1;
    }
    g.fillStyle = '#eee'; g.font = '12px ui-monospace, monospace';
    var w = vd.width_px && finite(vd.width_px[k]) ? ', lip width ' + vd.width_px[k].toFixed(1) + ' px' : (c ? '' : ', no corners');
    g.fillText('frame ' + (vd.first_frame + k) + ' at ' + vd.frame_t_s[k].toFixed(3) + ' s' + w, 8, cv.height - 6);
  }

  // ------------------------------------------------------------------------------------------
  // the cursor

  function buildStatic(doc) {
    V.layers = {coils: staticCoils(doc), tracks: staticTracks(doc)};
  }

  function setIndex(i, exact) {
    if (!V.doc) return;
    var tb = V.tb;
    if (!tb) { V.i = 0; V.t = 0; drawAll(); return; }
    V.i = clamp(Math.round(i), 0, tb.n - 1);
    if (exact !== false) V.t = tb.t0 + V.i * tb.dt;
    drawAll();
  }

  function setTime(t) {
    if (!V.tb) return;
    V.t = clamp(t, V.tb.t0, V.tb.t0 + (V.tb.n - 1) * V.tb.dt);
    setIndex((V.t - V.tb.t0) / V.tb.dt, false);
  }

  function drawAll() {
    if (V.doc.ema) drawCoils(V.i); else $('coils').getContext('2d', CTX).drawImage(V.layers.coils.canvas, 0, 0);
    drawTracks(V.i);
    drawVideo(V.t);
    var tb = V.tb, r = $('readout');
    if (!tb) { r.textContent = 'nothing to show'; return; }
    var samp = V.doc.ema ? ', EMA sample ' + (V.i * V.doc.ema.factor) +
      (V.doc.ema.factor > 1 ? ' (every ' + V.doc.ema.factor + 'th kept)' : '') : '';
    r.textContent = 't = ' + V.t.toFixed(3) + ' s' + samp + (V.frame >= 0 && V.doc.video ? ', frame ' + (V.doc.video.first_frame + V.frame) : '');
  }

  // ------------------------------------------------------------------------------------------
  // playing

  function play() {
    if (!V.tb || V.playing) return;
    if (V.i >= V.tb.n - 1) setIndex(0);
    V.playing = true;
    $('play').textContent = '❚❚ pause';
    var last = null;
    function frame(now) {
      if (!V.playing) return;
      if (last !== null) setTime(V.t + (now - last) / 1000 * parseFloat($('speed').value));
      last = now;
      if (V.i >= V.tb.n - 1) { stop(); return; }
      V.raf = requestAnimationFrame(frame);
    }
    V.raf = requestAnimationFrame(frame);
  }

  function stop() {
    V.playing = false;
    if (V.raf) cancelAnimationFrame(V.raf);
    $('play').textContent = '▶ play';
  }

  function onKey(ev) {
    var tag = ev.target && ev.target.tagName;
    if (tag === 'INPUT' || tag === 'SELECT' || tag === 'TEXTAREA') return;
    if (!V.doc) return;
    var n = ev.shiftKey ? 10 : 1;
    if (ev.key === 'ArrowRight') { stop(); setIndex(V.i + n); }
    else if (ev.key === 'ArrowLeft') { stop(); setIndex(V.i - n); }
    else if (ev.key === 'Home') { stop(); setIndex(0); }
    else if (ev.key === 'End') { stop(); setIndex(V.tb ? V.tb.n - 1 : 0); }
    else if (ev.key === ' ' || ev.key === 'Spacebar') { if (V.playing) stop(); else play(); }
    else if (ev.key === 'PageDown') step(1);
    else if (ev.key === 'PageUp') step(-1);
    else return;
    ev.preventDefault();
  }

  function onPointer(ev) {
    if (!V.doc || !V.layers || !(ev.buttons & 1) && ev.type === 'mousemove') return;
    var cv = $('tracks'), rect = cv.getBoundingClientRect(), L = V.layers.tracks;
    var x = (ev.clientX - rect.left) * cv.width / rect.width;
    stop();
    setTime(L.tr[0] + (x - TM.l) / L.W * (L.tr[1] - L.tr[0]));
  }

  V.state = function () {
    return {sweep: V.doc ? V.doc.name : null, shown: V.drawn || null, i: V.i, t: V.t, frame: V.frame, ready: V.ready,
      openedMs: V.openedMs, startMs: V.startMs, receivedMs: V.receivedMs, playing: V.playing, loads: V.loads, errors: V.errors.slice(),
      banner: $('banner').textContent, n: V.tb ? V.tb.n : 0};
  };
  V.load = load;
  V.setIndex = setIndex;

  function start() {
    V.startMs = performance.now();
    buildPicker();
    $('play').addEventListener('click', function () { if (V.playing) stop(); else play(); this.blur(); });
    $('speed').addEventListener('change', function () { this.blur(); });
    document.addEventListener('keydown', onKey);
    $('tracks').addEventListener('mousedown', onPointer);
    $('tracks').addEventListener('mousemove', onPointer);
    var m = /sweep=([^&]+)/.exec(location.hash), first = m ? decodeURIComponent(m[1]) : null;
    if (!first || !entry(first)) {  // the first usable pattern sweep, else any
      var ok = INDEX.sweeps.filter(function (e) { return e.status === 'ok'; });
      var pat = ok.filter(function (e) { return e.kind === 'pattern'; });
      first = (pat[0] || ok[0] || INDEX.sweeps[0] || {}).name;
    }
    V.wanted = first;
    filter();
    if (first) load(first);
    else $('banner').textContent = 'no sweeps';
  }

  if (document.readyState === 'loading') document.addEventListener('DOMContentLoaded', start);
  else start();
}());
