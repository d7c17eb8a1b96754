// isfgrasp grasp viewer: a small WebGL 1 renderer for the data embedded in this page
// (written for isfgrasp, no third-party code). Millimetres, object frame; matrices are
// column-major as WebGL expects. See docs/viewer.md of the isfgrasp sources.
"use strict";
(function () {
  var COLORS = {
    part: [0.42, 0.58, 0.80], cloud: [0.20, 0.36, 0.62], palm: [0.36, 0.37, 0.40],
    finger: [0.72, 0.74, 0.78], touch: [0.78, 0.0, 0.0], patch: [1.0, 0.55, 0.55],
    ghost: [0.15, 0.65, 0.30], table: [0.80, 0.70, 0.52], grid: [0.45, 0.38, 0.28],
    tablePoints: [0.62, 0.55, 0.42],
    camera: [0.10, 0.10, 0.10], background: [0.969, 0.969, 0.973]
  };
  var GHOST_ALPHA = 0.35, TABLE_ALPHA = 0.55, SEE_THROUGH_ALPHA = 0.3;

  var messageBox = document.getElementById("message"), panel = document.getElementById("panel");
  function panelVisible() { return !panel.classList.contains("hidden"); }
  function fail(text) {
    messageBox.textContent = text;
    messageBox.style.display = "block";
    document.body.setAttribute("data-viewer-error", text);
  }
  window.addEventListener("error", function (ev) { fail("viewer error: " + ev.message); });

  var data = JSON.parse(document.getElementById("isfgrasp-data").textContent);

  // ------------------------------------------------------------------ decoding
  function bytes(b64) {
    var s = atob(b64), out = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
    return out;
  }
  function floats(b64) { return b64 ? new Float32Array(bytes(b64).buffer) : new Float32Array(0); }
  function uints(b64) { return b64 ? new Uint32Array(bytes(b64).buffer) : new Uint32Array(0); }

  // ------------------------------------------------------------------ matrices
  function identity() { return [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]; }
  function multiply(a, b) {  // a * b, column-major
    var o = new Array(16);
    for (var c = 0; c < 4; c++) {
      for (var r = 0; r < 4; r++) {
        var s = 0;
        for (var k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
        o[c * 4 + r] = s;
      }
    }
    return o;
  }
  function perspective(fovy, aspect, near, far) {
    var f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1,
      0, 0, 2 * far * near * nf, 0];
  }
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function add(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
  function scale(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function cross(a, b) {
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  }
  function normalize(a) { var n = Math.sqrt(dot(a, a)) || 1; return scale(a, 1 / n); }
  function lookAt(eye, centre, up) {
    var f = normalize(sub(centre, eye)), s = normalize(cross(f, up)), u = cross(s, f);
    return [s[0], u[0], -f[0], 0, s[1], u[1], -f[1], 0, s[2], u[2], -f[2], 0,
      -dot(s, eye), -dot(u, eye), dot(f, eye), 1];
  }
  function normalMatrix(m) {  // rigid transforms: the rotation block
    return [m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]];
  }

  // ------------------------------------------------------------------ WebGL
  var canvas = document.getElementById("view");
  var gl = canvas.getContext("webgl", { alpha: false, antialias: true, preserveDrawingBuffer: true }) ||
    canvas.getContext("experimental-webgl", { alpha: false, preserveDrawingBuffer: true });
  if (!gl) {
    fail("This page draws with WebGL, which this browser does not offer here. " +
      "Open it in a current Chrome, Firefox or Safari with hardware acceleration on.");
    return;
  }
  var VS = [
    "attribute vec3 aPos; attribute vec3 aNormal; attribute vec3 aColor;",
    "uniform mat4 uModelView; uniform mat4 uProj; uniform mat3 uNormal;",
    "uniform float uPointSize;",
    "varying vec3 vN; varying vec3 vC; varying float vDepth;",
    "void main() {",
    "  vec4 p = uModelView * vec4(aPos, 1.0);",
    "  vN = uNormal * aNormal; vC = aColor; vDepth = -p.z;",
    "  gl_Position = uProj * p;",
    "  gl_PointSize = max(1.5, uPointSize / max(-p.z, 1e-3));",
    "}"].join("\n");
  var FS = [
    "precision mediump float;",
    "uniform float uAlpha; uniform float uLit; uniform vec2 uDepthRange;",
    "varying vec3 vN; varying vec3 vC; varying float vDepth;",
    "void main() {",
    "  vec3 c = vC;",
    "  if (uLit > 0.5) {",
    "    vec3 n = normalize(vN);",
    "    float d1 = abs(dot(n, normalize(vec3(0.3, 0.5, 1.0))));",
    "    float d2 = abs(dot(n, normalize(vec3(-0.6, -0.2, 0.5))));",
    "    c = vC * min(1.0, 0.38 + 0.50 * d1 + 0.17 * d2);",
    "  } else if (uLit < -0.5) {",  // points: darker with depth
    "    float t = clamp((vDepth - uDepthRange.x) / (uDepthRange.y - uDepthRange.x), 0.0, 1.0);",
    "    c = vC * (1.15 - 0.45 * t);",
    "  }",
    "  gl_FragColor = vec4(min(c, vec3(1.0)), uAlpha);",
    "}"].join("\n");

  function shader(type, src) {
    var s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }
  var program = gl.createProgram();
  gl.attachShader(program, shader(gl.VERTEX_SHADER, VS));
  gl.attachShader(program, shader(gl.FRAGMENT_SHADER, FS));
  gl.linkProgram(program);
  if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(program));
  gl.useProgram(program);
  var loc = {};
  ["aPos", "aNormal", "aColor"].forEach(function (n) { loc[n] = gl.getAttribLocation(program, n); });
  ["uModelView", "uProj", "uNormal", "uPointSize", "uAlpha", "uLit", "uDepthRange"].forEach(
    function (n) { loc[n] = gl.getUniformLocation(program, n); });

  function buffer(array) {
    var b = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.bufferData(gl.ARRAY_BUFFER, array, gl.STATIC_DRAW);
    return b;
  }

  // A triangle mesh unrolled to triangle vertices (no index extension needed); smooth
  // normals for the part, face normals otherwise.
  function triangles(positions, indices, smooth) {
    var n = indices.length, pos = new Float32Array(n * 3), nor = new Float32Array(n * 3);
    var vn = null, i, k, a, b, c;
    function faceNormal(a, b, c) {
      var p = [positions[3 * a], positions[3 * a + 1], positions[3 * a + 2]];
      var u = [positions[3 * b] - p[0], positions[3 * b + 1] - p[1], positions[3 * b + 2] - p[2]];
      var v = [positions[3 * c] - p[0], positions[3 * c + 1] - p[1], positions[3 * c + 2] - p[2]];
      return cross(u, v);  // length = 2 area: area-weighted when summed
    }
    if (smooth) {
      vn = new Float32Array(positions.length);
      for (i = 0; i < n; i += 3) {
        a = indices[i]; b = indices[i + 1]; c = indices[i + 2];
        var fn = faceNormal(a, b, c);
        for (k = 0; k < 3; k++) {
          vn[3 * a + k] += fn[k]; vn[3 * b + k] += fn[k]; vn[3 * c + k] += fn[k];
        }
      }
    }
    for (i = 0; i < n; i += 3) {
      var f = smooth ? null : normalize(faceNormal(indices[i], indices[i + 1], indices[i + 2]));
      for (var j = 0; j < 3; j++) {
        var v = indices[i + j];
        for (k = 0; k < 3; k++) {
          pos[3 * (i + j) + k] = positions[3 * v + k];
          nor[3 * (i + j) + k] = smooth ? vn[3 * v + k] : f[k];
        }
      }
    }
    return { pos: buffer(pos), nor: buffer(nor), count: n, indices: indices };
  }
  function touchColors(indices, touch) {  // per triangle vertex: dark red where touching
    var out = new Float32Array(indices.length * 3);
    for (var i = 0; i < indices.length; i++) {
      var c = touch[indices[i]] ? COLORS.touch : COLORS.patch;
      out[3 * i] = c[0]; out[3 * i + 1] = c[1]; out[3 * i + 2] = c[2];
    }
    return buffer(out);
  }
  function points(positions) { return { pos: buffer(positions), count: positions.length / 3 }; }

  // ------------------------------------------------------------------ scene data
  var part = data.object.kind === "mesh"
    ? triangles(floats(data.object.positions), uints(data.object.indices), true)
    : points(floats(data.object.positions));
  if (data.object.on_table) {  // cloud points on the table: table colour, not the part's
    var onTable = bytes(data.object.on_table), pc = new Float32Array(onTable.length * 3);
    for (var t = 0; t < onTable.length; t++) {
      var col = onTable[t] ? COLORS.tablePoints : COLORS.cloud;
      pc[3 * t] = col[0]; pc[3 * t + 1] = col[1]; pc[3 * t + 2] = col[2];
    }
    part.colors = buffer(pc);
  }
  var links = data.links.map(function (l) {
    var m = triangles(floats(l.positions), uints(l.indices), false);
    m.color = l.finger ? COLORS.finger : COLORS.palm;
    return m;
  });
  var patches = data.patches.map(function (p) {
    var m = triangles(floats(p.positions), uints(p.indices), false);
    m.link = p.link;
    return m;
  });
  var grasps = data.grasps.map(function (g) {
    var poses = floats(g.poses), pre = g.pregrasp ? floats(g.pregrasp) : null;
    function split(a) {
      var out = [];
      for (var i = 0; i < data.links.length; i++) out.push(Array.prototype.slice.call(a, 16 * i, 16 * i + 16));
      return out;
    }
    return {
      info: g, poses: split(poses), pregrasp: pre ? split(pre) : null,
      colors: g.touch.map(function (t, i) { return touchColors(patches[i].indices, bytes(t)); })
    };
  });
  var table = null, grid = null, cameraLines = null;
  if (data.scene.table) {
    var c4 = floats(data.scene.table.corners);
    var quad = new Float32Array([0, 1, 2, 0, 2, 3].reduce(function (acc, i) {
      return acc.concat([c4[3 * i], c4[3 * i + 1], c4[3 * i + 2]]);
    }, []));
    var n = data.scene.table.plane, normals = new Float32Array(18);
    for (var i = 0; i < 6; i++) { normals[3 * i] = n[0]; normals[3 * i + 1] = n[1]; normals[3 * i + 2] = n[2]; }
    table = { pos: buffer(quad), nor: buffer(normals), count: 6 };
    grid = points(floats(data.scene.table.grid));
  }
  if (data.scene.camera_lines) cameraLines = points(floats(data.scene.camera_lines));

  // ------------------------------------------------------------------ camera
  var V = data.view, DEG = Math.PI / 180;
  var cam = {};
  function resetCamera() {
    cam.az = V.azimuth_deg; cam.el = V.elevation_deg; cam.zoom = 1; cam.target = V.target.slice();
  }
  resetCamera();
  function eyeDirection() {
    var a = cam.az * DEG, e = cam.el * DEG;
    return add(add(scale(V.e1, Math.cos(e) * Math.cos(a)), scale(V.e2, Math.cos(e) * Math.sin(a))),
      scale(V.up, Math.sin(e)));
  }
  function cameraMatrices() {
    var w = canvas.width, h = canvas.height, aspect = w / Math.max(h, 1);
    // with the panel open on a wide window, centre the part in the space beside it
    var covered = panelVisible() ? (panel.offsetLeft + panel.offsetWidth) * (window.devicePixelRatio || 1) : 0;
    if (covered > 0.5 * w) covered = 0;
    var free = (w - covered) / Math.max(h, 1);
    var fovy = V.fov_deg * DEG, fovx = 2 * Math.atan(Math.tan(fovy / 2) * free);
    var dist = V.radius / Math.sin(Math.min(fovy, fovx) / 2) * cam.zoom;
    var eye = add(cam.target, scale(eyeDirection(), dist));
    var up = Math.abs(cam.el) > 89.9 ? V.e1 : V.up;
    var near = Math.max(dist - 4 * V.radius, dist * 0.01), far = dist + 4 * V.radius;
    var proj = perspective(fovy, aspect, near, far);
    proj[8] -= covered / w;  // shift by covered / 2 pixels: x_clip += (covered / w) w_clip
    return { view: lookAt(eye, cam.target, up), proj: proj, dist: dist, near: near, far: far };
  }

  // ------------------------------------------------------------------ drawing
  function attrib(name, buf) {
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.enableVertexAttribArray(loc[name]);
    gl.vertexAttribPointer(loc[name], 3, gl.FLOAT, false, 0, 0);
  }
  function constant(name, v) { gl.disableVertexAttribArray(loc[name]); gl.vertexAttrib3f(loc[name], v[0], v[1], v[2]); }
  function draw(mode, mesh, model, camera, color, alpha, lit, colors) {
    var mv = multiply(camera.view, model);
    gl.uniformMatrix4fv(loc.uModelView, false, mv);
    gl.uniformMatrix3fv(loc.uNormal, false, normalMatrix(mv));
    gl.uniform1f(loc.uAlpha, alpha);
    gl.uniform1f(loc.uLit, lit);
    attrib("aPos", mesh.pos);
    if (mesh.nor) attrib("aNormal", mesh.nor); else constant("aNormal", [0, 0, 1]);
    if (colors) attrib("aColor", colors); else constant("aColor", color);
    gl.drawArrays(mode, 0, mesh.count);
  }
  var state = { index: 0, seeThrough: false, ghost: true };
  function render() {
    var w = Math.max(1, Math.round(canvas.clientWidth * (window.devicePixelRatio || 1)));
    var h = Math.max(1, Math.round(canvas.clientHeight * (window.devicePixelRatio || 1)));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    gl.viewport(0, 0, w, h);
    var bg = COLORS.background;
    gl.clearColor(bg[0], bg[1], bg[2], 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    gl.depthMask(true);
    gl.disable(gl.BLEND);
    var camera = cameraMatrices(), I = identity();
    gl.uniformMatrix4fv(loc.uProj, false, camera.proj);
    gl.uniform2f(loc.uDepthRange, camera.dist - V.radius, camera.dist + V.radius);
    gl.uniform1f(loc.uPointSize, 3.0 * camera.dist * Math.min(w, h) / 900);
    var grasp = grasps[state.index];
    if (grasp) {
      links.forEach(function (m, i) { draw(gl.TRIANGLES, m, grasp.poses[i], camera, m.color, 1, 1); });
      gl.enable(gl.POLYGON_OFFSET_FILL);
      gl.polygonOffset(-1, -4);  // patches lie on their finger's surface: draw them on top
      patches.forEach(function (m, i) {
        draw(gl.TRIANGLES, m, grasp.poses[m.link], camera, null, 1, 1, grasp.colors[i]);
      });
      gl.disable(gl.POLYGON_OFFSET_FILL);
    }
    if (data.object.kind === "mesh") {
      if (!state.seeThrough) draw(gl.TRIANGLES, part, I, camera, COLORS.part, 1, 1);
    } else {
      draw(gl.POINTS, part, I, camera, COLORS.cloud, 1, -1, part.colors);
    }
    if (grid) draw(gl.LINES, grid, I, camera, COLORS.grid, 1, 0);
    if (cameraLines) draw(gl.LINES, cameraLines, I, camera, COLORS.camera, 1, 0);
    // translucent things last, without writing depth
    gl.enable(gl.BLEND);
    gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
    gl.depthMask(false);
    if (table) draw(gl.TRIANGLES, table, I, camera, COLORS.table, TABLE_ALPHA, 1);
    if (grasp && grasp.pregrasp && state.ghost) {
      links.forEach(function (m, i) { draw(gl.TRIANGLES, m, grasp.pregrasp[i], camera, COLORS.ghost, GHOST_ALPHA, 1); });
    }
    if (data.object.kind === "mesh" && state.seeThrough) {
      gl.enable(gl.CULL_FACE);  // one layer of the part, not front and back blended
      draw(gl.TRIANGLES, part, I, camera, COLORS.part, SEE_THROUGH_ALPHA, 1);
      gl.disable(gl.CULL_FACE);
    }
    gl.depthMask(true);
  }
  var pending = false;
  function redraw() {
    if (pending) return;
    pending = true;
    window.requestAnimationFrame(function () { pending = false; render(); });
  }

  // ------------------------------------------------------------------ panel
  function fmt(v, digits, unit) { return v === null || v === undefined ? "-" : v.toFixed(digits) + unit; }
  function esc(s) { return String(s).replace(/[&<>"]/g, function (c) { return "&#" + c.charCodeAt(0) + ";"; }); }
  function yesNo(v) { return v === null || v === undefined ? "-" : (v ? "yes" : '<span class="bad">no</span>'); }
  var info = document.getElementById("info"), counter = document.getElementById("counter");
  var slider = document.getElementById("slider");
  document.getElementById("title").textContent = data.title;
  var notes = [];
  if (data.grasps.length < data.total_grasps) notes.push("first " + data.grasps.length + " of " + data.total_grasps + " grasps");
  var s = data.summary;
  if (s.samples !== undefined) notes.push(s.samples + " samples, " + s.collision_free + " collision-free, " + s.executable + " executable");
  if (data.object.kind === "cloud") notes.push("point cloud, " + data.object.count + (data.object.total > data.object.count ? " of " + data.object.total : "") + " points");
  document.getElementById("title").insertAdjacentHTML("afterend", '<div class="note">' + notes.map(esc).join("<br>") + "</div>");
  var legend = [["part", data.object.kind === "mesh" ? COLORS.part : COLORS.cloud], ["palm", COLORS.palm],
    ["finger", COLORS.finger], ["patch touching", COLORS.touch], ["patch", COLORS.patch]];
  if (grasps.some(function (g) { return g.pregrasp; })) legend.push(["pre-grasp", COLORS.ghost]);
  else document.getElementById("ghostbox").style.display = "none";
  if (table) legend.push(["table", COLORS.table]);
  document.getElementById("legend").innerHTML = legend.map(function (l) {
    var c = l[1].map(function (x) { return Math.round(255 * x); });
    return '<span style="background:rgb(' + c.join(",") + ')"></span>' + esc(l[0]);
  }).join(" ");
  slider.max = String(Math.max(1, grasps.length));

  function showInfo() {
    var g = grasps[state.index];
    if (!g) {
      counter.textContent = "none";
      info.innerHTML = '<tr><td colspan="2" class="bad">this file holds no grasp</td></tr>';
      return;
    }
    var d = g.info, rows = [];
    counter.textContent = (state.index + 1) + " / " + grasps.length;
    rows.push(["rank", esc(d.rank)]);
    rows.push(["fit error", fmt(d.fit_error_mm, 3, " mm")]);
    var cov = Object.keys(d.coverage).map(function (k) { return esc(k) + " " + Math.round(100 * d.coverage[k]) + " %"; });
    rows.push(["coverage", cov.length ? cov.join("<br>") : "-"]);
    rows.push(["hold force", d.hold_force_n === null ? '<span class="bad">no grip force holds it</span>'
      : fmt(d.hold_force_n, 3, " N per finger")]);
    if (d.width_mm !== null || d.aperture_mm === null) rows.push(["width", fmt(d.width_mm, 1, " mm")]);
    else rows.push(["aperture", fmt(d.aperture_mm, 1, " mm")]);
    rows.push(["executable", yesNo(d.executable)]);
    rows.push(["collision-free", yesNo(d.collision_free)]);
    if (g.pregrasp) rows.push(["pre-grasp", state.ghost ? "shown in green" : "hidden (g)"]);
    info.innerHTML = rows.map(function (r) { return "<tr><td>" + r[0] + "</td><td>" + r[1] + "</td></tr>"; }).join("");
    document.body.setAttribute("data-grasp", String(state.index + 1));
  }
  function select(i, fromHash) {
    if (!grasps.length) { showInfo(); redraw(); return; }
    state.index = Math.min(grasps.length - 1, Math.max(0, i));
    slider.value = String(state.index + 1);
    showInfo();
    if (!fromHash) {
      try { history.replaceState(null, "", "#grasp=" + (state.index + 1)); } catch (e) { /* file: URLs may refuse */ }
    }
    redraw();
  }
  function readHash() {
    var params = {};
    location.hash.replace(/^#/, "").split("&").forEach(function (kv) {
      var p = kv.split("=");
      if (p.length === 2) params[decodeURIComponent(p[0])] = decodeURIComponent(p[1]);
    });
    var num = function (k) { var v = parseFloat(params[k]); return isFinite(v) ? v : null; };
    if (num("az") !== null) cam.az = num("az");
    if (num("el") !== null) cam.el = Math.max(-90, Math.min(90, num("el")));
    if (num("zoom") !== null && num("zoom") > 0) cam.zoom = num("zoom");
    if (num("seethrough") !== null) { state.seeThrough = num("seethrough") > 0; seeThrough.checked = state.seeThrough; }
    if (num("panel") !== null) showPanel(num("panel") > 0);
    if (num("ghost") !== null) { state.ghost = num("ghost") > 0; ghost.checked = state.ghost; }
    select(num("grasp") !== null ? Math.round(num("grasp")) - 1 : state.index, true);
  }

  // ------------------------------------------------------------------ input
  document.getElementById("prev").addEventListener("click", function () { select(state.index - 1); });
  document.getElementById("next").addEventListener("click", function () { select(state.index + 1); });
  slider.addEventListener("input", function () { select(parseInt(slider.value, 10) - 1); });
  var showButton = document.getElementById("show");
  function showPanel(on) {
    panel.classList.toggle("hidden", !on);
    showButton.style.display = on ? "none" : "block";
    redraw();
  }
  document.getElementById("hide").addEventListener("click", function () { showPanel(false); });
  showButton.addEventListener("click", function () { showPanel(true); });
  var seeThrough = document.getElementById("seethrough"), ghost = document.getElementById("ghost");
  seeThrough.addEventListener("change", function () { state.seeThrough = seeThrough.checked; redraw(); });
  ghost.addEventListener("change", function () { state.ghost = ghost.checked; showInfo(); redraw(); });
  window.addEventListener("keydown", function (ev) {
    if (ev.target && ev.target.tagName === "INPUT" && ev.target.type !== "checkbox" && ev.target.type !== "range") return;
    var k = ev.key;
    if (k === "ArrowRight" || k === "ArrowDown" || k === "PageDown" || k === "n" || k === " ") select(state.index + 1);
    else if (k === "ArrowLeft" || k === "ArrowUp" || k === "PageUp" || k === "p") select(state.index - 1);
    else if (k === "Home") select(0);
    else if (k === "End") select(grasps.length - 1);
    else if (k === "h") showPanel(panel.classList.contains("hidden"));
    else if (k === "r") { resetCamera(); redraw(); }
    else if (k === "s") { seeThrough.checked = !seeThrough.checked; state.seeThrough = seeThrough.checked; redraw(); }
    else if (k === "g") { ghost.checked = !ghost.checked; state.ghost = ghost.checked; showInfo(); redraw(); }
    else return;
    ev.preventDefault();
  });
  var drag = null;
  canvas.addEventListener("contextmenu", function (ev) { ev.preventDefault(); });
  canvas.addEventListener("pointerdown", function (ev) {
    drag = { x: ev.clientX, y: ev.clientY, pan: ev.button === 2 || ev.shiftKey || ev.button === 1 };
    canvas.setPointerCapture(ev.pointerId);
  });
  canvas.addEventListener("pointerup", function () { drag = null; });
  canvas.addEventListener("pointermove", function (ev) {
    if (!drag) return;
    var dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
    drag.x = ev.clientX; drag.y = ev.clientY;
    if (drag.pan) {
      var c = cameraMatrices(), v = c.view;
      var right = [v[0], v[4], v[8]], up = [v[1], v[5], v[9]];
      var k = 2 * c.dist * Math.tan(V.fov_deg * DEG / 2) / Math.max(canvas.clientHeight, 1);
      cam.target = add(cam.target, add(scale(right, -dx * k), scale(up, dy * k)));
    } else {
      cam.az -= dx * 0.4;
      cam.el = Math.max(-89, Math.min(89, cam.el + dy * 0.4));
    }
    redraw();
  });
  canvas.addEventListener("wheel", function (ev) {
    ev.preventDefault();
    cam.zoom = Math.max(0.05, Math.min(20, cam.zoom * Math.exp(ev.deltaY * 0.001)));
    redraw();
  }, { passive: false });
  canvas.addEventListener("dblclick", function () { resetCamera(); redraw(); });
  window.addEventListener("resize", redraw);
  window.addEventListener("hashchange", function () { readHash(); });

  readHash();
  render();  // draw now, so the first frame is there when the page has loaded
  document.body.setAttribute("data-viewer-ready", "1");
})();
