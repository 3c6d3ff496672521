// hybridform report animation: robots, edges of the active formation, mode label, and under
// [sensing] the sensing graph (pairs within range) of each frame.
// Reads the JSON island #hf-data (written by hybridform.reporting._html.animation_data);
// draws on #anim-canvas; controls: #anim-play, #anim-slider, #anim-speed.
// Text reaches the page only through textContent / fillText, never innerHTML.
(function () {
  "use strict";
  var island = document.getElementById("hf-data");
  var canvas = document.getElementById("anim-canvas");
  if (!island || !canvas) { return; }
  var D = JSON.parse(island.textContent);
  var ctx = canvas.getContext("2d");
  var slider = document.getElementById("anim-slider");
  var playBtn = document.getElementById("anim-play");
  var speedSel = document.getElementById("anim-speed");
  var timeOut = document.getElementById("anim-time");
  var modeOut = document.getElementById("anim-mode");
  var costOut = document.getElementById("anim-costs");
  var sensingBox = document.getElementById("anim-sensing");
  var graphOut = document.getElementById("anim-graph");
  var T = D.t.length, N = D.robots.length;
  if (T === 0) {
    document.getElementById("anim-time").textContent = "no finite samples to animate";
    document.getElementById("anim-play").disabled = true;
    return;
  }
  var frame = 0, playing = false, simTime = D.t[0], lastWall = null;

  // world bounds: every point, obstacle and the goal, with a margin
  var xmin = Infinity, xmax = -Infinity, ymin = Infinity, ymax = -Infinity;
  function grow(x, y, r) {
    xmin = Math.min(xmin, x - r); xmax = Math.max(xmax, x + r);
    ymin = Math.min(ymin, y - r); ymax = Math.max(ymax, y + r);
  }
  for (var k = 0; k < T; k++) { for (var i = 0; i < N; i++) { grow(D.points[k][i][0], D.points[k][i][1], D.radius); } }
  D.obstacles.forEach(function (o) { grow(o.center[0], o.center[1], o.radius); });
  if (D.goal) { grow(D.goal.position[0], D.goal.position[1], D.goal.stop_radius); }
  var pad = 0.05 * Math.max(xmax - xmin, ymax - ymin, 1e-6);
  xmin -= pad; xmax += pad; ymin -= pad; ymax += pad;

  var W = 0, H = 0, scale = 1, ox = 0, oy = 0;
  function layout() {
    var dpr = window.devicePixelRatio || 1;
    var rect = canvas.getBoundingClientRect();
    W = rect.width || 640; H = rect.height || 540;
    canvas.width = Math.round(W * dpr); canvas.height = Math.round(H * dpr);
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    scale = Math.min(W / (xmax - xmin), H / (ymax - ymin));
    ox = (W - scale * (xmax - xmin)) / 2; oy = (H - scale * (ymax - ymin)) / 2;
  }
  function cx(x) { return ox + scale * (x - xmin); }
  function cy(y) { return H - oy - scale * (y - ymin); }

  // a "nice" length for ticks and the scale bar: 1, 2 or 5 × 10^k m, about `target` m
  function nice(target) {
    var p = Math.pow(10, Math.floor(Math.log10(target))), m = target / p;
    return (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10) * p;
  }
  function fmtM(v) { return String(Math.round(v * 1e6) / 1e6); }
  // axes: light grid lines with their coordinates [m] along the bottom and left edges, and a
  // scale bar (bottom right); what is drawn is recorded on the canvas (data-*) for tests
  function axes() {
    var step = nice((xmax - xmin) / 6), x0 = Math.ceil(xmin / step) * step, y0 = Math.ceil(ymin / step) * step;
    var xs = [], ys = [];
    ctx.save();
    ctx.strokeStyle = "#e4e4e4"; ctx.lineWidth = 1; ctx.fillStyle = "#777"; ctx.font = "10px sans-serif";
    for (var x = x0; x <= xmax + 1e-9; x += step) {
      ctx.beginPath(); ctx.moveTo(cx(x), cy(ymin)); ctx.lineTo(cx(x), cy(ymax)); ctx.stroke();
      ctx.textAlign = "center"; ctx.fillText(fmtM(x), cx(x), cy(ymin) - 3); xs.push(fmtM(x));
    }
    for (var y = y0; y <= ymax + 1e-9; y += step) {
      ctx.beginPath(); ctx.moveTo(cx(xmin), cy(y)); ctx.lineTo(cx(xmax), cy(y)); ctx.stroke();
      ctx.textAlign = "left"; ctx.fillText(fmtM(y), cx(xmin) + 3, cy(y) - 2); ys.push(fmtM(y));
    }
    var bar = nice((xmax - xmin) / 5), px = bar * scale, bx = cx(xmax) - px - 12, by = cy(ymin) - 22;
    ctx.strokeStyle = "#111"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(bx, by); ctx.lineTo(bx + px, by);
    ctx.moveTo(bx, by - 4); ctx.lineTo(bx, by + 4); ctx.moveTo(bx + px, by - 4); ctx.lineTo(bx + px, by + 4);
    ctx.stroke();
    ctx.fillStyle = "#111"; ctx.font = "11px sans-serif"; ctx.textAlign = "center";
    ctx.fillText(fmtM(bar) + " m", bx + px / 2, by - 6);
    ctx.restore();
    canvas.dataset.scaleBar = fmtM(bar) + " m"; canvas.dataset.scalePx = String(px);
    canvas.dataset.pxPerM = String(scale);
    canvas.dataset.xTicks = xs.join(" "); canvas.dataset.yTicks = ys.join(" ");
  }

  function circle(x, y, r, fill, stroke, dash) {
    ctx.beginPath(); ctx.arc(cx(x), cy(y), Math.max(scale * r, 1.5), 0, 2 * Math.PI);
    ctx.setLineDash(dash || []);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = 1; ctx.stroke(); }
    ctx.setLineDash([]);
  }

  // the sensing graph of frame k as a flat pair list [i1, k1, i2, k2, ...]: the pairs the
  // data carries (computed from the unrounded positions), else from the frame's points
  function sensedAt(k) {
    if (D.sensed) { return D.sensed[k]; }
    var out = [], pts = D.points[k], r2 = D.sensing_range * D.sensing_range;
    for (var a = 0; a < N; a++) {
      for (var c = a + 1; c < N; c++) {
        var dx = pts[a][0] - pts[c][0], dy = pts[a][1] - pts[c][1];
        if (dx * dx + dy * dy <= r2) { out.push(a, c); }
      }
    }
    return out;
  }
  function connected(links) {
    var seen = [true], front = [0], count = 1, adj = [];
    for (var i = 0; i < N; i++) { adj.push([]); if (i) { seen.push(false); } }
    for (var s = 0; s < links.length; s += 2) { adj[links[s]].push(links[s + 1]); adj[links[s + 1]].push(links[s]); }
    while (front.length) {
      var v = front.pop();
      adj[v].forEach(function (w) { if (!seen[w]) { seen[w] = true; count++; front.push(w); } });
    }
    return count === N;
  }

  function draw() {
    ctx.clearRect(0, 0, W, H);
    axes();
    var labels = [];
    D.obstacles.forEach(function (o, k) {
      circle(o.center[0], o.center[1], o.radius, "#bbbbbb", "#555555");
      ctx.fillStyle = "#333"; ctx.font = "11px sans-serif"; ctx.textAlign = "center";
      ctx.fillText("O" + (k + 1), cx(o.center[0]), cy(o.center[1]) + 4);  // as in the figures and tables
      labels.push("O" + (k + 1));
    });
    canvas.dataset.obstacles = labels.join(" ");
    if (D.goal) {
      var g = D.goal.position;
      circle(g[0], g[1], D.goal.stop_radius, null, "#2ca02c", [5, 4]);
      ctx.fillStyle = "#2ca02c"; ctx.font = "bold 18px sans-serif"; ctx.textAlign = "center";
      ctx.fillText("\u2605", cx(g[0]), cy(g[1]) + 6);
    }
    // trails up to the current frame
    for (var i = 0; i < N; i++) {
      ctx.beginPath(); ctx.strokeStyle = D.robots[i].colour; ctx.globalAlpha = 0.45; ctx.lineWidth = 1.2;
      for (var k = 0; k <= frame; k++) {
        var p = D.points[k][i];
        if (k === 0) { ctx.moveTo(cx(p[0]), cy(p[1])); } else { ctx.lineTo(cx(p[0]), cy(p[1])); }
      }
      ctx.stroke(); ctx.globalAlpha = 1;
    }
    var m = D.mode[frame], mode = D.modes[m], pts = D.points[frame];
    if (D.sensing_range !== null) {
      var links = sensedAt(frame);
      if (sensingBox && sensingBox.checked) {
        ctx.strokeStyle = "#888"; ctx.lineWidth = 0.8; ctx.setLineDash([3, 3]);
        for (var s = 0; s < links.length; s += 2) {
          var pa = pts[links[s]], pc = pts[links[s + 1]];
          ctx.beginPath(); ctx.moveTo(cx(pa[0]), cy(pa[1])); ctx.lineTo(cx(pc[0]), cy(pc[1]));
          ctx.stroke();
        }
        ctx.setLineDash([]);
      }
      if (graphOut) {
        var conn = connected(links);
        graphOut.textContent = (links.length / 2) + " links, " + (conn ? "connected" : "disconnected");
        graphOut.setAttribute("data-links", String(links.length / 2));
        graphOut.setAttribute("data-connected", conn ? "true" : "false");
        graphOut.className = conn ? "readout" : "readout warn";
      }
    }
    ctx.strokeStyle = mode.colour; ctx.lineWidth = 2;
    mode.pairs.forEach(function (e) {
      ctx.beginPath(); ctx.moveTo(cx(pts[e[0]][0]), cy(pts[e[0]][1])); ctx.lineTo(cx(pts[e[1]][0]), cy(pts[e[1]][1]));
      ctx.stroke();
    });
    for (var r = 0; r < N; r++) {
      var b = D.bodies[frame][r];
      circle(b[0], b[1], D.radius, "rgba(255,255,255,0.85)", D.robots[r].colour);
      if (D.heading) {
        var th = D.heading[frame][r];
        ctx.beginPath(); ctx.strokeStyle = D.robots[r].colour; ctx.lineWidth = 1.5;
        ctx.moveTo(cx(b[0]), cy(b[1]));
        ctx.lineTo(cx(b[0] + 1.6 * D.radius * Math.cos(th)), cy(b[1] + 1.6 * D.radius * Math.sin(th)));
        ctx.stroke();
      }
      circle(pts[r][0], pts[r][1], 0.25 * D.radius, D.robots[r].colour, null);
      ctx.fillStyle = "#111"; ctx.font = "12px sans-serif"; ctx.textAlign = "left";
      ctx.fillText(D.robots[r].name, cx(b[0]) + 6, cy(b[1]) - 6);
    }
    ctx.fillStyle = mode.colour; ctx.font = "bold 15px sans-serif"; ctx.textAlign = "left";
    ctx.fillText(mode.name + "   t = " + D.t[frame].toFixed(2) + " s", 10, 20);
    timeOut.textContent = D.t[frame].toFixed(3) + " s";
    timeOut.setAttribute("data-t", String(D.t[frame]));
    modeOut.textContent = mode.name;
    costOut.textContent = D.modes.map(function (md, j) {
      var c = D.costs[frame][j];
      return "G[" + md.name + "] = " + (c === null ? "n/a" : c.toPrecision(3));
    }).join(", ");
    modeOut.style.color = mode.colour;
    slider.value = String(frame);
  }

  // last frame whose time is <= tq (after a switch: the new mode)
  function frameAt(tq) {
    var lo = 0, hi = T - 1;
    if (tq <= D.t[0]) { return 0; }
    while (lo < hi) { var mid = (lo + hi + 1) >> 1; if (D.t[mid] <= tq) { lo = mid; } else { hi = mid - 1; } }
    return lo;
  }
  function seek(tq) { simTime = tq; frame = frameAt(tq); draw(); }
  function setPlaying(on) {
    playing = on; lastWall = null;
    playBtn.textContent = on ? "Pause" : "Play";
    playBtn.setAttribute("aria-pressed", on ? "true" : "false");
    if (on) {
      if (frame >= T - 1) { seek(D.t[0]); }
      window.requestAnimationFrame(tick);
    }
  }
  function tick(wall) {
    if (!playing) { return; }
    if (lastWall !== null) {
      simTime += (wall - lastWall) / 1000 * parseFloat(speedSel.value);
      frame = frameAt(simTime);
      draw();
      if (frame >= T - 1) { setPlaying(false); return; }
    }
    lastWall = wall;
    window.requestAnimationFrame(tick);
  }

  slider.min = "0"; slider.max = String(T - 1); slider.step = "1";
  slider.addEventListener("input", function () { frame = parseInt(slider.value, 10); simTime = D.t[frame]; draw(); });
  playBtn.addEventListener("click", function () { setPlaying(!playing); });
  if (sensingBox) { sensingBox.addEventListener("change", draw); }
  Array.prototype.forEach.call(document.querySelectorAll("#events tbody tr[data-t]"), function (row) {
    row.addEventListener("click", function () {
      setPlaying(false); seek(parseFloat(row.getAttribute("data-t")));
      canvas.scrollIntoView({ block: "nearest" });
    });
  });
  window.addEventListener("resize", function () { layout(); draw(); });
  layout(); draw();
})();
