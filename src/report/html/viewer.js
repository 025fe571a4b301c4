// bedpose report page: sortable tables and the case browser (a 2D canvas with a hand-written
// orbit projection of the mat, the bed's two planes and the skeletons). Plain JavaScript, no
// libraries, no network. With ?selftest=1 the page checks itself and writes the result as JSON
// into #selftest-result.
(function () {
  'use strict';
  var errors = [];
  var violations = [];
  window.addEventListener('error', function (e) { errors.push(String(e.message)); });
  document.addEventListener('securitypolicyviolation', function (e) {
    violations.push(e.blockedURI + ' (' + e.violatedDirective + ')');
  });
  var params = new URLSearchParams(window.location.search);
  function $(id) { return document.getElementById(id); }
  function fmt(x, dp) { return (x === null || x === undefined || !isFinite(x)) ? '—' : x.toFixed(dp); }

  // ---- sortable tables: click a header; numbers by their data-raw value, else by text ----
  function makeSortable(table) {
    var heads = table.querySelectorAll('thead th');
    heads.forEach(function (th, col) {
      th.addEventListener('click', function () {
        var asc = !th.classList.contains('asc');
        heads.forEach(function (h) { h.classList.remove('asc', 'desc'); });
        th.classList.add(asc ? 'asc' : 'desc');
        var body = table.tBodies[0];
        var rows = Array.prototype.slice.call(body.rows);
        var key = function (tr) {
          var td = tr.cells[col];
          if (!td) return { n: NaN, s: '' };
          var raw = td.hasAttribute('data-raw') ? td.getAttribute('data-raw') : td.textContent;
          return { n: raw.trim() === '' ? NaN : Number(raw), s: td.textContent };
        };
        var keyed = rows.map(function (tr, i) { return { tr: tr, k: key(tr), i: i }; });
        keyed.sort(function (a, b) {
          var c;
          if (!isNaN(a.k.n) && !isNaN(b.k.n)) c = a.k.n - b.k.n;
          else if (isNaN(a.k.n) !== isNaN(b.k.n)) c = isNaN(a.k.n) ? 1 : -1;
          else c = a.k.s.localeCompare(b.k.s);
          return (asc ? c : -c) || a.i - b.i;
        });
        keyed.forEach(function (x) { body.appendChild(x.tr); });
      });
    });
  }
  document.querySelectorAll('table.sortable').forEach(function (t) {
    makeSortable(t);
    t.querySelectorAll('td[data-raw]').forEach(function (td) {
      if (td.getAttribute('data-raw') !== td.textContent) td.title = td.getAttribute('data-raw');
    });
  });

  // ?section=<id>: show only that section (under the header), e.g. for a screenshot.
  if (params.has('section')) {
    document.querySelectorAll('body > section').forEach(function (sec) { sec.hidden = sec.id !== params.get('section'); });
  }

  var dataEl = $('bedpose-data');
  var D = dataEl ? JSON.parse(dataEl.textContent) : null;
  var canvas = $('view3d');
  var ctx = canvas ? canvas.getContext('2d') : null;
  var S = {
    m: 0, list: [], pos: 0, yaw: 0.55, pitch: 0.8, dist: 2700,
    hits: [], mcDrawn: 0, fkDrawn: 0, sig: '', playing: null, drag: null,
  };

  // ---- geometry: the mat frame in mm (x to the participant's left, y to the head, z up) ----
  function geom(posture) {
    var m = D.mat, d = m.pitch_mm;
    var beta = posture === 'seated' ? m.seated_angle_deg * Math.PI / 180 : 0;
    var yh = (m.rows + m.pad - 1 - (m.head_rest_rows - 0.5)) * d;
    return {
      d: d, yh: yh, beta: beta,
      // A point of the flat (unfolded) mat, folded onto the head rest beyond the hinge.
      bend: function (x, y) {
        if (y <= yh) return [x, y, 0];
        var s = y - yh;
        return [x, yh + s * Math.cos(beta), s * Math.sin(beta)];
      },
      cell: function (r, c) { return [(c + m.pad) * d, (m.rows + m.pad - 1 - r) * d]; },
    };
  }
  function camera() {
    var m = D.mat, d = m.pitch_mm;
    var t = [(m.pad + (m.cols - 1) / 2) * d, (m.pad + (m.rows - 1) / 2) * d, 250];
    var cp = Math.cos(S.pitch), sp = Math.sin(S.pitch);
    var eye = [t[0] + S.dist * cp * Math.sin(S.yaw), t[1] - S.dist * cp * Math.cos(S.yaw), t[2] + S.dist * sp];
    var f = norm(sub(t, eye));
    var r = norm(cross(f, [0, 0, 1]));
    var u = cross(r, f);
    var F = canvas.height * 1.15;
    return function (p) {
      var v = sub(p, eye);
      var z = dot(v, f);
      if (z < 50) return null;
      return [canvas.width / 2 + F * dot(v, r) / z, canvas.height / 2 - F * dot(v, u) / z, z];
    };
  }
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { var l = Math.sqrt(dot(a, a)) || 1; return [a[0] / l, a[1] / l, a[2] / l]; }
  function bwr(t) {
    t = isFinite(t) ? Math.min(1, Math.max(0, t)) : 0;
    if (t <= 0.5) { var u = Math.round(255 * t / 0.5); return 'rgb(' + u + ',' + u + ',255)'; }
    var w = Math.round(255 * (1 - (t - 0.5) / 0.5));
    return 'rgb(255,' + w + ',' + w + ')';
  }
  // A stored point; a missing coordinate (NaN in the results) arrives as null.
  function valid(p) {
    return !!p && [0, 1, 2].every(function (k) { return typeof p[k] === 'number' && isFinite(p[k]); });
  }

  // ---- drawing ----
  function poly(P, pts, fill, stroke) {
    var q = pts.map(P);
    if (q.some(function (x) { return !x; })) return;
    ctx.beginPath();
    ctx.moveTo(q[0][0], q[0][1]);
    for (var i = 1; i < q.length; i++) ctx.lineTo(q[i][0], q[i][1]);
    ctx.closePath();
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.stroke(); }
  }
  function line(P, a, b, color, width, dash) {
    if (!valid(a) || !valid(b)) return;
    var p = P(a), q = P(b);
    if (!p || !q) return;
    ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash || []);
    ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
    ctx.setLineDash([]);
  }
  function dotAt(P, a, r, fill, stroke, hit) {
    if (!valid(a)) return;
    var p = P(a);
    if (!p) return;
    ctx.beginPath(); ctx.arc(p[0], p[1], r, 0, 2 * Math.PI);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = 1.5; ctx.stroke(); }
    if (hit) { hit.x = p[0]; hit.y = p[1]; S.hits.push(hit); }
  }
  function drawBed(P, G) {
    var m = D.mat, d = G.d, x0 = (m.pad - 4.5) * d, x1 = (m.pad + m.cols + 3.5) * d;
    var y0 = (m.pad - 4.5) * d, y1 = (m.rows + m.pad + 3.5) * d;
    ctx.lineWidth = 1;
    poly(P, [[x0, y0, 0], [x1, y0, 0], [x1, G.yh, 0], [x0, G.yh, 0]], '#d9d9d9', '#999');
    poly(P, [G.bend(x0, G.yh), G.bend(x1, G.yh), G.bend(x1, y1), G.bend(x0, y1)], '#c8c8c8', '#999');
    line(P, [x0, G.yh, 0], [x1, G.yh, 0], '#666', 2);
  }
  function drawMat(P, G, pressure) {
    var m = D.mat, cells = [];
    for (var r = 0; r < m.rows; r++) {
      for (var c = 0; c < m.cols; c++) {
        var xy = G.cell(r, c), h = G.d / 2;
        var pts = [G.bend(xy[0] - h, xy[1] - h), G.bend(xy[0] + h, xy[1] - h), G.bend(xy[0] + h, xy[1] + h), G.bend(xy[0] - h, xy[1] + h)];
        var q = P(G.bend(xy[0], xy[1]));
        cells.push({ pts: pts, z: q ? q[2] : 0, v: pressure ? pressure[r * m.cols + c] : null });
      }
    }
    cells.sort(function (a, b) { return b.z - a.z; });
    ctx.lineWidth = 0.5;
    cells.forEach(function (k) {
      if (pressure) poly(P, k.pts, bwr(k.v / m.saturation), bwr(k.v / m.saturation));
      else poly(P, k.pts, '#eef2f7', '#b8c4d6');
    });
  }
  function draw() {
    if (!ctx) return;
    var fr = current();
    S.hits = []; S.mcDrawn = 0; S.fkDrawn = 0;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = '#fafafa';
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (!fr) { ctx.fillStyle = '#333'; ctx.fillText('No frame matches the selection.', 20, 30); S.sig = ''; return; }
    var P = camera(), G = geom(fr.posture), meth = D.methods[S.m];
    var sc = fr.showcase;
    drawBed(P, G);
    drawMat(P, G, sc && sc.pressure ? D.pressure[sc.pressure] : null);
    var showGt = $('chk-gt').checked;
    if (showGt) {
      D.edges.forEach(function (e) { line(P, fr.gt[e[0]], fr.gt[e[1]], '#00a000', 3); });
    }
    for (var j = 0; j < fr.pred.length; j++) line(P, fr.gt[j], fr.pred[j], 'rgba(200,0,0,0.6)', 1, [4, 3]);
    var named = {};
    D.joints.forEach(function (n, j) { named[n] = fr.pred[j]; });
    var fk = sc && sc.extra.length;
    if (fk) {
      sc.extra_names.forEach(function (n, k) { named[n] = sc.extra[k]; });
      D.fk_bones.forEach(function (b) { line(P, named[b[0]], named[b[1]], '#333', 5); line(P, named[b[0]], named[b[1]], '#ffd000', 3); });
    } else {
      D.edges.forEach(function (e) { line(P, fr.pred[e[0]], fr.pred[e[1]], '#333', 5); line(P, fr.pred[e[0]], fr.pred[e[1]], '#ffd000', 3); });
    }
    if (sc && sc.mc.length && $('chk-mc').checked) {
      ctx.fillStyle = 'rgba(255,110,0,0.75)';
      sc.mc.forEach(function (pass) {
        pass.forEach(function (p) {
          var q = valid(p) && P(p);
          if (q) { ctx.fillRect(q[0] - 2, q[1] - 2, 4, 4); S.mcDrawn++; }
        });
      });
    }
    if (fk) {
      sc.extra_names.forEach(function (n, k) {
        dotAt(P, sc.extra[k], 4, '#fff', '#b08f00', { label: n + ' (FK, unlabelled): no stored truth or error' });
        S.fkDrawn++;
      });
    }
    D.joints.forEach(function (n, j) {
      var sd = fr.std ? ', MC std ' + fmt(fr.std[j], 1) + ' mm' : ', no MC std';
      if (showGt) dotAt(P, fr.gt[j], 4.5, '#00c000', '#000', { j: j, label: n + ' (truth): error ' + fmt(fr.err[j], 1) + ' mm' + sd });
      dotAt(P, fr.pred[j], 4.5, '#ffd000', '#000', { j: j, label: n + ' (estimate): error ' + fmt(fr.err[j], 1) + ' mm' + sd });
    });
    S.sig = fr.pred.map(function (p) { var q = valid(p) && P(p); return q ? q[0].toFixed(1) + ',' + q[1].toFixed(1) : '-'; }).join(';');
    ctx.fillStyle = '#111';
    ctx.font = '14px sans-serif';
    ctx.fillText(meth.name + ': p' + fr.participant + ' frame ' + fr.frame + ' (' + fr.posture + ', ' + fr.subset + ')  MPJPE ' + fmt(fr.mpjpe, 1) + ' mm', 12, 20);
    ctx.font = '12px sans-serif';
    ctx.fillText(sc && sc.pressure ? 'pressure image stored (showcase frame)' : 'no pressure image stored for this frame: bare mat', 12, 38);
    if (fr.posture === 'seated') ctx.fillText('head rest drawn at the paper\'s ' + D.mat.seated_angle_deg + '° (the bed angle is not stored)', 12, 54);
  }

  // ---- selection ----
  function current() { var i = S.list[S.pos]; return i === undefined ? null : D.methods[S.m].frames[i]; }
  function options(sel, values, keep) {
    sel.innerHTML = '';
    ['all'].concat(values).forEach(function (v) {
      var o = document.createElement('option');
      o.value = String(v); o.textContent = String(v);
      sel.appendChild(o);
    });
    sel.value = values.map(String).indexOf(keep) >= 0 ? keep : 'all';
  }
  function uniq(key) {
    var seen = {}, out = [];
    D.methods[S.m].frames.forEach(function (f) { if (!seen[f[key]]) { seen[f[key]] = 1; out.push(f[key]); } });
    return out.sort(function (a, b) { return typeof a === 'number' ? a - b : String(a).localeCompare(String(b)); });
  }
  function refilter(keepFrame) {
    var p = $('sel-participant').value, po = $('sel-posture').value, mo = $('sel-motion').value;
    var frames = D.methods[S.m].frames;
    S.list = [];
    frames.forEach(function (f, i) {
      if ((p === 'all' || String(f.participant) === p) && (po === 'all' || f.posture === po) && (mo === 'all' || f.motion === mo)) S.list.push(i);
    });
    var at = keepFrame === undefined ? -1 : S.list.indexOf(keepFrame);
    S.pos = at >= 0 ? at : 0;
    var slider = $('sel-frame');
    slider.max = String(Math.max(0, S.list.length - 1));
    slider.value = String(S.pos);
    update();
  }
  function setMethod(m) {
    S.m = m;
    $('sel-method').value = String(m);
    options($('sel-participant'), uniq('participant'), $('sel-participant').value);
    options($('sel-posture'), uniq('posture'), $('sel-posture').value);
    options($('sel-motion'), uniq('motion'), $('sel-motion').value);
    var w = $('worst');
    w.innerHTML = '';
    D.methods[m].worst.forEach(function (i) {
      var f = D.methods[m].frames[i];
      var li = document.createElement('li');
      li.textContent = 'p' + f.participant + ' frame ' + f.frame + ' (' + f.posture + ', ' + f.motion + '): ' + fmt(f.mpjpe, 1) + ' mm';
      li.setAttribute('data-frame', String(i));
      li.addEventListener('click', function () { jump(i); });
      w.appendChild(li);
    });
    refilter();
  }
  function jump(i) {
    ['sel-participant', 'sel-posture', 'sel-motion'].forEach(function (id) { $(id).value = 'all'; });
    refilter(i);
  }
  function update() {
    $('sel-frame').value = String(S.pos);
    var fr = current(), meth = D.methods[S.m];
    var info = $('frame-info'), tb = $('joint-table').tBodies[0];
    tb.innerHTML = '';
    document.querySelectorAll('#worst li').forEach(function (li) {
      li.classList.toggle('current', Number(li.getAttribute('data-frame')) === S.list[S.pos]);
    });
    if (!fr) { info.textContent = 'No held frame matches the selection.'; draw(); return; }
    var sc = fr.showcase;
    info.innerHTML = '';
    [
      meth.name + ' (' + meth.spec + '), fold ' + fr.fold,
      'participant ' + fr.participant + ', frame ' + fr.frame + ', ' + fr.posture + ', subset ' + fr.subset + ', motion ' + fr.motion,
      'frame MPJPE ' + fmt(fr.mpjpe, 1) + ' mm; test frame ' + (fr.index + 1) + ' of ' + meth.n_frames + ' (held: ' + fr.why.join(', ') + (sc ? ' ★' : '') + ')',
      'frame ' + (S.pos + 1) + ' of ' + S.list.length + ' held frames in this selection',
      sc ? ('pressure image ' + (sc.pressure ? 'stored' : 'missing') + '; ' + (sc.mc.length ? sc.mc.length + ' MC-dropout samples' : 'no MC-dropout samples') + (sc.extra.length ? '; ' + sc.extra.length + ' unlabelled FK joints' : '')) : 'stored for this frame: the 10 markers (truth, estimate, error' + (fr.std ? ', MC std' : '') + ')',
    ].forEach(function (t) { var p = document.createElement('p'); p.textContent = t; info.appendChild(p); });
    D.joints.forEach(function (n, j) {
      var tr = document.createElement('tr');
      [n, fmt(fr.err[j], 1), fr.std ? fmt(fr.std[j], 1) : '—'].forEach(function (t) {
        var td = document.createElement('td'); td.textContent = t; tr.appendChild(td);
      });
      tb.appendChild(tr);
    });
    draw();
  }
  function step(k) {
    if (!S.list.length) return;
    S.pos = (S.pos + k + S.list.length) % S.list.length;
    update();
  }
  function play() {
    if (S.playing) { clearInterval(S.playing); S.playing = null; $('btn-play').textContent = 'play 7 Hz'; return; }
    S.playing = setInterval(function () { step(1); }, 1000 / 7);
    $('btn-play').textContent = 'pause';
  }
  function hover(ev) {
    var rect = canvas.getBoundingClientRect();
    var x = (ev.clientX - rect.left) * canvas.width / rect.width, y = (ev.clientY - rect.top) * canvas.height / rect.height;
    var best = null, bd = 81;
    S.hits.forEach(function (h) { var d = (h.x - x) * (h.x - x) + (h.y - y) * (h.y - y); if (d < bd) { bd = d; best = h; } });
    var tip = $('tooltip');
    var rows = $('joint-table').tBodies[0].rows;
    for (var r = 0; r < rows.length; r++) rows[r].classList.toggle('hot', !!best && best.j === r);
    if (!best) { tip.hidden = true; return null; }
    tip.hidden = false;
    tip.textContent = best.label;
    tip.style.left = (best.x * rect.width / canvas.width + 12) + 'px';
    tip.style.top = (best.y * rect.height / canvas.height - 8) + 'px';
    return best.label;
  }

  function init() {
    var sel = $('sel-method');
    D.methods.forEach(function (m, i) {
      var o = document.createElement('option');
      o.value = String(i); o.textContent = m.name;
      sel.appendChild(o);
    });
    sel.addEventListener('change', function () { setMethod(Number(sel.value)); });
    ['sel-participant', 'sel-posture', 'sel-motion'].forEach(function (id) {
      $(id).addEventListener('change', function () { refilter(S.list[S.pos]); });
    });
    $('sel-frame').addEventListener('input', function () { S.pos = Number($('sel-frame').value); update(); });
    $('btn-prev').addEventListener('click', function () { step(-1); });
    $('btn-next').addEventListener('click', function () { step(1); });
    $('btn-play').addEventListener('click', play);
    $('chk-mc').addEventListener('change', draw);
    $('chk-gt').addEventListener('change', draw);
    $('btn-reset').addEventListener('click', function () { S.yaw = 0.55; S.pitch = 0.8; S.dist = 2700; draw(); });
    canvas.addEventListener('mousedown', function (e) { S.drag = [e.clientX, e.clientY]; canvas.style.cursor = 'grabbing'; });
    window.addEventListener('mouseup', function () { S.drag = null; canvas.style.cursor = 'grab'; });
    window.addEventListener('mousemove', function (e) {
      if (!S.drag) return;
      S.yaw -= (e.clientX - S.drag[0]) * 0.01;
      S.pitch = Math.max(0.05, Math.min(1.5, S.pitch + (e.clientY - S.drag[1]) * 0.01));
      S.drag = [e.clientX, e.clientY];
      draw();
    });
    canvas.addEventListener('mousemove', function (e) { if (!S.drag) hover(e); });
    canvas.addEventListener('wheel', function (e) {
      e.preventDefault();
      S.dist = Math.max(800, Math.min(12000, S.dist * Math.exp(e.deltaY * 0.001)));
      draw();
    }, { passive: false });
    // URL: ?method=<spec or label>&p=<participant>&f=<frame>&yaw=&pitch=&dist=&mc=0&section=<id>
    var want = params.get('method');
    var m = 0;
    D.methods.forEach(function (x, i) { if (want && (x.spec === want || x.label === want || x.name === want)) m = i; });
    if (params.get('mc') === '0') $('chk-mc').checked = false;
    ['yaw', 'pitch', 'dist'].forEach(function (k) { if (params.has(k) && isFinite(Number(params.get(k)))) S[k] = Number(params.get(k)); });
    setMethod(m);
    if (params.has('p') && params.has('f')) {
      D.methods[m].frames.forEach(function (f, i) {
        if (String(f.participant) === params.get('p') && String(f.frame) === params.get('f')) jump(i);
      });
    }
  }

  // ---- self-test (?selftest=1) ----
  function canvasHash() {
    var px = ctx.getImageData(0, 0, canvas.width, canvas.height).data;
    var h = 2166136261, colors = {}, n = 0;
    for (var i = 0; i < px.length; i += 4) {
      var v = (px[i] << 16) | (px[i + 1] << 8) | px[i + 2];
      h = Math.imul(h ^ v, 16777619) >>> 0;
      if (!colors[v] && n < 1000) { colors[v] = 1; n++; }
    }
    return { hash: h.toString(16), colors: n };
  }
  function selftest() {
    var r = { errors: errors };
    var t1 = $('table1');
    if (t1) {
      r.table1 = {
        headers: Array.prototype.map.call(t1.tHead.rows[0].cells, function (th) { return th.textContent; }),
        rows: Array.prototype.map.call(t1.tBodies[0].rows, function (tr) {
          return Array.prototype.map.call(tr.cells, function (td) { return { raw: td.getAttribute('data-raw'), text: td.textContent }; });
        }),
      };
      // Sort by the last numeric column ascending, then check the order.
      var col = r.table1.headers.indexOf('Overall');
      if (col >= 0) {
        t1.tHead.rows[0].cells[col].click();
        var v = Array.prototype.map.call(t1.tBodies[0].rows, function (tr) { return Number(tr.cells[col].getAttribute('data-raw') || NaN); })
          .filter(function (x) { return !isNaN(x); });
        r.sorted = v.every(function (x, i) { return i === 0 || v[i - 1] <= x; });
      }
    }
    if (D && ctx) {
      var a = canvasHash();
      r.canvas = a; r.sig = S.sig; r.frame = current() && [current().participant, current().frame];
      r.hits = S.hits.length;
      var h = S.hits[S.hits.length - 1];
      if (h) {
        var rect = canvas.getBoundingClientRect();
        r.hover = hover({ clientX: rect.left + h.x * rect.width / canvas.width, clientY: rect.top + h.y * rect.height / canvas.height });
      }
      var slider = $('sel-frame');
      slider.value = String((S.pos + 1) % Math.max(1, S.list.length));
      slider.dispatchEvent(new Event('input'));
      var b = canvasHash();
      r.canvas_after = b; r.sig_after = S.sig; r.frame_after = current() && [current().participant, current().frame];
      r.frame_changed = a.hash !== b.hash && r.sig !== r.sig_after;
      // The MC cloud and the FK's joints: the first showcase frame with samples (and
      // unlabelled joints, if any method has them).
      r.mc_points = 0; r.fk_points = 0;
      var fkAny = D.methods.some(function (m) { return m.frames.some(function (f) { return f.showcase && f.showcase.extra.length; }); });
      D.methods.some(function (m, mi) {
        return m.frames.some(function (f, i) {
          if (!f.showcase || !f.showcase.mc.length || (fkAny && !f.showcase.extra.length)) return false;
          setMethod(mi); jump(i);
          r.mc_points = S.mcDrawn; r.fk_points = S.fkDrawn; r.mc_frame = [m.spec, f.participant, f.frame];
          return true;
        });
      });
      r.methods = D.methods.length;
      // Orbit (drag) and zoom (wheel), as a mouse would.
      var before = canvasHash().hash, yaw0 = S.yaw, dist0 = S.dist, box = canvas.getBoundingClientRect();
      canvas.dispatchEvent(new MouseEvent('mousedown', { clientX: box.left + 100, clientY: box.top + 100, bubbles: true }));
      window.dispatchEvent(new MouseEvent('mousemove', { clientX: box.left + 160, clientY: box.top + 120 }));
      window.dispatchEvent(new MouseEvent('mouseup', {}));
      canvas.dispatchEvent(new WheelEvent('wheel', { deltaY: 300, bubbles: true, cancelable: true }));
      r.orbit = { yaw: S.yaw !== yaw0, zoom: S.dist > dist0, redrawn: canvasHash().hash !== before };
      // Play for one second: about 7 frames.
      var p0 = S.pos;
      $('btn-play').click();
      setTimeout(function () {
        r.played = (S.pos - p0 + S.list.length) % S.list.length;
        $('btn-play').click();
        finish(r);
      }, 1000);
      return;
    }
    finish(r);
  }
  function finish(r) {
    r.resources = performance.getEntriesByType('resource').map(function (e) { return e.name; });
    r.violations = violations;
    var out = $('selftest-result');
    out.textContent = JSON.stringify(r);
    out.hidden = false;
  }

  try {
    if (D && canvas) init();
  } catch (e) {
    errors.push('init: ' + e.message);
  }
  // After the load event and one more turn, so that every request and CSP report is in.
  if (params.get('selftest') === '1') {
    window.addEventListener('load', function () {
      setTimeout(function () {
        try { selftest(); } catch (e) {
          errors.push('selftest: ' + e.message);
          $('selftest-result').textContent = JSON.stringify({ errors: errors });
          $('selftest-result').hidden = false;
        }
      }, 0);
    });
  }
})();
