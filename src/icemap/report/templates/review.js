/* icemap report: the analyst's review and the interactive map. Hand-written, no library, offline.
   Decisions live in localStorage under "icemap-review:v1:<run key>" (every report opened from disk
   shares one origin, so the run key keeps runs apart). A run with none starts from the decisions
   read back with `icemap report --review`, else from the newest decisions kept for another run of
   the same source, carried over by time and position (the rule of icemap/report/review.py). */
(function () {
  "use strict";
  var D = JSON.parse(document.getElementById("icemap-data").textContent);
  var PREFIX = "icemap-review:v1:";
  var KEY = PREFIX + D.run.key;
  var TIME_SLACK_S = 1.0, DISTANCE_M = 1.0;
  // Tiles and table rows are drawn a page at a time from the data: a long dive has 10^5
  // anomalies, too many elements for a page that must open in a second or two.
  var TILE_PAGE = 60, ROW_PAGE = 100;
  var A = D.anomalies, items = {}, all = [], anomalyKeys = [], foiKeys = [];
  A.id.forEach(function (id, i) {
    var ms = [];
    D.methods.forEach(function (m, b) { if ((A.m[i] >> b) & 1) ms.push(m); });
    var it = {kind: "anomaly", key: "a:" + id, id: id, row: i, methods: ms, frame: A.frame[i],
              time_s: A.time_s[i], t0: A.t0[i], t1: A.t1[i], x: A.x[i], y: A.y[i],
              size_m: A.size_m[i]};
    items[it.key] = it; all.push(it); anomalyKeys.push(it.key);
  });
  D.foi.forEach(function (it) { items[it.key] = it; all.push(it); foiKeys.push(it.key); });
  D.items = all;
  var state = {run: D.run, decisions: {}, updated: null};
  var storageOk = true;

  function $(id) { return document.getElementById(id); }
  function nowIso() { return new Date().toISOString(); }
  function note(text) { var n = $("rv-note"); n.textContent = text; n.hidden = !text; }

  // ------------------------------------------------------------------ storage and carry-over
  function fits(d, it) {
    var dt0 = d.t0 != null ? d.t0 : d.time_s, dt1 = d.t1 != null ? d.t1 : d.time_s;
    if (dt0 == null || dt1 == null || it.t0 == null || it.t1 == null) return null;
    if (it.t0 > dt1 + TIME_SLACK_S || dt0 > it.t1 + TIME_SLACK_S) return null;
    var cost = Math.abs((d.time_s != null ? d.time_s : dt0) - (it.time_s != null ? it.time_s : it.t0));
    if (d.x != null && d.y != null && it.x != null && it.y != null) {
      var dist = Math.hypot(d.x - it.x, d.y - it.y);
      if (dist > Math.max(DISTANCE_M, it.size_m || 0)) return null;
      cost += dist;
    }
    return cost;
  }
  function carryOver(decisions) {  // decisions: list of {key, kind, t0, ...} -> {key: decision}
    var out = {}, later = [], pairs = [];
    decisions.forEach(function (d) {
      var it = items[d.key];
      if (it && it.kind === d.kind && fits(d, it) !== null) { if (!out[it.key]) out[it.key] = d; }
      else later.push(d);
    });
    later.forEach(function (d, n) {
      D.items.forEach(function (it) {
        if (it.kind !== d.kind || out[it.key]) return;
        var c = fits(d, it);
        if (c !== null) pairs.push([c, n, it.key]);
      });
    });
    pairs.sort(function (a, b) { return a[0] - b[0]; });
    var used = {};
    pairs.forEach(function (p) {
      if (!used[p[1]] && !out[p[2]]) { out[p[2]] = later[p[1]]; used[p[1]] = true; }
    });
    var res = {};
    Object.keys(out).forEach(function (k) {
      var d = out[k];
      res[k] = {status: d.status || null, "class": d["class"] || null, note: d.note || "",
                updated: d.updated || null};
    });
    return res;
  }
  function asList(st) {
    return Object.keys(st.decisions).map(function (k) {
      var d = st.decisions[k], it = (st.items || {})[k] || items[k] || {};
      return {key: k, kind: it.kind, status: d.status, "class": d["class"], note: d.note,
              time_s: it.time_s, t0: it.t0, t1: it.t1, x: it.x, y: it.y};
    });
  }
  function load() {
    var raw = null;
    try { raw = window.localStorage.getItem(KEY); } catch (e) { storageOk = false; }
    if (raw) {
      try { state = JSON.parse(raw); state.decisions = state.decisions || {}; return; }
      catch (e) { /* a damaged entry: start again */ }
    }
    if (D.imported) {
      state.decisions = D.imported;
      note(Object.keys(D.imported).length + " decisions from the review file given to icemap report --review.");
      save();
      return;
    }
    if (!storageOk) return;
    var best = null;
    for (var i = 0; i < window.localStorage.length; i++) {
      var k = window.localStorage.key(i);
      if (!k || k.indexOf(PREFIX) !== 0 || k === KEY) continue;
      try {
        var o = JSON.parse(window.localStorage.getItem(k));
        var same = o.run && ((D.run.sha256 && o.run.sha256 === D.run.sha256) ||
                             (!D.run.sha256 && o.run.source === D.run.source));
        if (same && o.decisions && (!best || (o.updated || "") > (best.updated || ""))) best = o;
      } catch (e) { /* not ours */ }
    }
    if (best) {
      state.decisions = carryOver(asList(best));
      var n = Object.keys(state.decisions).length;
      if (n) {
        note(n + " decisions carried over from an earlier run of this video (" + best.run.out +
             "), matched by time and position.");
        save();
      }
    }
  }
  function save() {
    state.updated = nowIso();
    state.run = D.run;
    state.items = {};
    Object.keys(state.decisions).forEach(function (k) {
      var it = items[k];
      if (it) state.items[k] = {kind: it.kind, time_s: it.time_s, t0: it.t0, t1: it.t1, x: it.x,
                                y: it.y, size_m: it.size_m};
    });
    try { window.localStorage.setItem(KEY, JSON.stringify(state)); }
    catch (e) {
      storageOk = false;
      note("This browser does not keep the decisions (storage is off or full): export them before closing the page.");
    }
  }

  // ------------------------------------------------------------------ controls
  var current = null;  // the key of the selected candidate
  function elOf(key) { return document.querySelector('[data-rv="' + key + '"]'); }
  function decision(key) { return state.decisions[key] || {status: null, "class": null, note: ""}; }
  function setDecision(key, change) {
    var d = Object.assign({}, decision(key), change, {updated: nowIso()});
    if (!d.status && !d["class"] && !d.note) delete state.decisions[key];
    else state.decisions[key] = d;
    save();
    paint(key);
    summarise();
  }
  function build(el) {
    var key = el.getAttribute("data-rv"), box = el.querySelector(".rv-ctl");
    if (!box) return;
    var acc = document.createElement("button"), rej = document.createElement("button");
    acc.type = rej.type = "button";
    acc.className = "acc"; acc.textContent = "✓ accept"; acc.title = "accept (a)";
    rej.className = "rej"; rej.textContent = "✗ reject"; rej.title = "reject (x)";
    acc.addEventListener("click", function () {
      select(key, false);
      setDecision(key, {status: decision(key).status === "accepted" ? null : "accepted"});
    });
    rej.addEventListener("click", function () {
      select(key, false);
      setDecision(key, {status: decision(key).status === "rejected" ? null : "rejected"});
    });
    var sel = document.createElement("select");
    sel.title = "class (1-9)";
    var o = document.createElement("option"); o.value = ""; o.textContent = "class…"; sel.appendChild(o);
    D.classes.forEach(function (c, i) {
      var op = document.createElement("option"); op.value = c;
      op.textContent = (i < 9 ? (i + 1) + " " : "") + c; sel.appendChild(op);
    });
    sel.addEventListener("change", function () { setDecision(key, {"class": sel.value || null}); });
    var txt = document.createElement("input");
    txt.type = "text"; txt.placeholder = "note (t)"; txt.maxLength = 500;
    txt.addEventListener("change", function () { setDecision(key, {note: txt.value}); });
    txt.addEventListener("keydown", function (ev) {
      if (ev.key === "Enter" || ev.key === "Escape") { txt.blur(); setDecision(key, {note: txt.value}); }
    });
    box.appendChild(acc); box.appendChild(rej); box.appendChild(sel); box.appendChild(txt);
    el.addEventListener("click", function (ev) {
      if (ev.target.closest("a,button,select,input")) return;
      select(key, false);
    });
    el.addEventListener("focusin", function (ev) {
      // Focus that lands on one of the tile's own controls (the note field reached by a click,
      // Tab or assistive input) stays there: the tile becomes current without taking it.
      if (current !== key) select(key, false, ev.target === el);
    });
    paintEl(el, decision(key));
  }
  function paintEl(el, d) {
    el.classList.toggle("rv-accepted", d.status === "accepted");
    el.classList.toggle("rv-rejected", d.status === "rejected");
    el.classList.toggle("current", el.getAttribute("data-rv") === current);
    var b = el.querySelector(".rv-ctl");
    if (!b || !b.querySelector(".acc")) return;
    b.querySelector(".acc").classList.toggle("on", d.status === "accepted");
    b.querySelector(".rej").classList.toggle("on", d.status === "rejected");
    b.querySelector("select").value = d["class"] || "";
    var t = b.querySelector("input");
    if (document.activeElement !== t) t.value = d.note || "";
  }
  function paintStatus(td, d) {
    td.textContent = (d.status || "") + (d["class"] ? " · " + d["class"] : "");
    td.className = "nowrap" + (d.status ? " st-" + d.status : "");
  }
  function paintMark(g, d) {
    g.classList.toggle("rv-accepted", d.status === "accepted");
    g.classList.toggle("rv-rejected", d.status === "rejected");
  }
  function paint(key) {
    var d = decision(key);
    document.querySelectorAll('[data-rv="' + key + '"]').forEach(function (el) { paintEl(el, d); });
    document.querySelectorAll('[data-rv-status="' + key + '"]').forEach(function (td) { paintStatus(td, d); });
    var g = document.querySelector('#map-svg .an[data-key="' + key + '"]');
    if (g) paintMark(g, d);
  }
  var perMethod = {};  // anomalies per method, counted once
  D.methods.forEach(function (m) { perMethod[m] = 0; });
  all.forEach(function (it) {
    if (it.kind === "anomaly") it.methods.forEach(function (m) { perMethod[m]++; });
  });
  function summarise() {  // over the decisions only: a long dive has 10^5 candidates
    var acc = 0, rej = 0, total = all.length, per = {};
    D.methods.forEach(function (m) { per[m] = [perMethod[m], 0, 0]; });
    Object.keys(state.decisions).forEach(function (key) {
      var it = items[key], s = state.decisions[key].status;
      if (!it) return;
      if (s === "accepted") acc++; else if (s === "rejected") rej++;
      if (it.kind !== "anomaly") return;
      it.methods.forEach(function (m) {
        var c = per[m];
        if (s === "accepted") c[1]++; else if (s === "rejected") c[2]++;
      });
    });
    $("rv-counts").textContent = acc + " accepted · " + rej + " rejected · " +
      (total - acc - rej) + " undecided";
    document.querySelectorAll("#rv-live tr[data-method]").forEach(function (tr) {
      var c = per[tr.getAttribute("data-method")] || [0, 0, 0], a = c[1], r = c[2];
      var td = tr.querySelectorAll("td");
      td[1].textContent = c[0]; td[2].textContent = a + r; td[3].textContent = a; td[4].textContent = r;
      td[5].textContent = a + r ? (100 * a / (a + r)).toFixed(1) + " %" : "n/a";
    });
    var cls = $("rv-class"), have = {};
    Array.prototype.forEach.call(cls.options, function (o) { have[o.value] = true; });
    Object.keys(state.decisions).forEach(function (k) {
      var c = state.decisions[k]["class"];
      if (c && !have[c]) { var o = document.createElement("option"); o.value = o.textContent = c; cls.appendChild(o); have[c] = true; }
    });
  }

  // ------------------------------------------------------------------ drawing the pages
  function fixed(v, digits) { return v == null || !isFinite(v) ? "" : (+v).toFixed(digits); }
  function num(v) {
    if (v == null || !isFinite(v)) return "";
    return String(Math.round(v)).replace(/\B(?=(\d{3})+(?!\d))/g, "\u2009");
  }
  function make(tag, cls, text) {
    var e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text != null) e.textContent = text;
    return e;
  }
  function badge(m) {
    var b = make("span", "badge", m); b.style.background = D.colours[m] || "#999999"; return b;
  }
  function swatch(m) {
    var s = make("span", "swatch"); s.style.background = D.colours[m] || "#999999"; s.title = m;
    return s;
  }
  function pics(it) { return A.pics[String(it.id)] || [null, null]; }
  var inGallery = {};
  D.gallery.forEach(function (f) { inGallery[f] = true; });
  function tile(it) {
    var el = make("div", "chip rv"), p = pics(it), i = it.row;
    el.id = "tile-" + it.id; el.setAttribute("data-rv", it.key);
    el.setAttribute("data-methods", it.methods.join(";")); el.tabIndex = -1;
    var a = make("a");
    if (p[1]) {
      a.href = p[0] || p[1];
      var img = make("img"); img.src = p[1]; img.alt = "anomaly " + it.id; a.appendChild(img);
    } else {
      a.appendChild(make("span", "nopic", "no picture (report.max_tiles): icemap report --tiles-for " + (it.methods[0] || "METHOD")));
    }
    el.appendChild(a);
    var id = make("a"); id.href = "#anomaly-" + it.id; id.appendChild(make("b", null, "#" + it.id));
    el.appendChild(id);
    if (A.static[i]) el.appendChild(make("span", "muted", " (static)"));
    el.appendChild(document.createTextNode(" "));
    it.methods.forEach(function (m) { el.appendChild(swatch(m)); el.appendChild(document.createTextNode(" ")); });
    el.appendChild(document.createTextNode("t = " + fixed(it.time_s, 1) + " s"));
    el.appendChild(make("div", "rv-ctl"));
    build(el);
    return el;
  }
  function cell(tr, text, cls) { var td = make("td", cls, text); tr.appendChild(td); return td; }
  function row(it) {
    var tr = make("tr"), i = it.row, p = pics(it);
    tr.id = "anomaly-" + it.id;
    cell(tr, null, "n").appendChild(make("b", null, String(it.id)));
    var pic = cell(tr);
    if (p[1]) {
      var a = make("a"); a.href = p[0] || p[1];
      var img = make("img", "chipimg"); img.src = p[1]; img.alt = "anomaly " + it.id;
      a.appendChild(img); pic.appendChild(a);
    }
    var ms = cell(tr, null, "nowrap");
    it.methods.forEach(function (m) { ms.appendChild(badge(m)); });
    cell(tr, num(A.n[i]), "n");
    cell(tr, num(A.first[i]) + "–" + num(A.last[i]), "n");
    var bf = cell(tr, null, "n");
    if (it.frame != null && inGallery[it.frame]) {
      var l = make("a", null, num(it.frame)); l.href = "#frame-" + it.frame; bf.appendChild(l);
    } else bf.textContent = num(it.frame);
    cell(tr, fixed(it.time_s, 2), "n");
    if (D.has_positions) { cell(tr, fixed(it.x, 2), "n"); cell(tr, fixed(it.y, 2), "n"); cell(tr, fixed(it.size_m, 2), "n"); }
    if (D.geographic) { cell(tr, fixed(A.lat ? A.lat[i] : null, 6), "n"); cell(tr, fixed(A.lon ? A.lon[i] : null, 6), "n"); }
    cell(tr, A.static[i] ? "yes" : "");
    var st = cell(tr, null, "nowrap"); st.setAttribute("data-rv-status", it.key);
    paintStatus(st, decision(it.key));
    return tr;
  }
  var shown = anomalyKeys.slice(), shownAt = null, tilePage = 0, rowPage = 0;
  function position(key) {  // where key is in the filtered anomalies
    if (!shownAt) { shownAt = {}; shown.forEach(function (k, i) { shownAt[k] = i; }); }
    return shownAt[key];
  }
  function pager(id, page, size, draw) {
    var box = $(id);
    if (!box) return;
    box.textContent = "";
    var pages = Math.max(1, Math.ceil(shown.length / size));
    if (shown.length <= size && shown.length === anomalyKeys.length) { box.hidden = true; return; }
    box.hidden = false;
    var prev = make("button", "prev", "‹"), next = make("button", "next", "›");
    prev.type = next.type = "button";
    prev.title = "previous page"; next.title = "next page";
    prev.disabled = page <= 0; next.disabled = page >= pages - 1;
    prev.addEventListener("click", function () { draw(page - 1); });
    next.addEventListener("click", function () { draw(page + 1); });
    var first = page * size;
    var label = shown.length ? (first + 1) + "–" + Math.min(first + size, shown.length) : "0";
    box.appendChild(prev);
    box.appendChild(make("span", "range", label + " of " + num(shown.length) +
      (shown.length < anomalyKeys.length ? " shown (" + num(anomalyKeys.length) + " in all)" : "")));
    box.appendChild(next);
  }
  function drawTiles(page) {
    var box = $("tiles");
    if (!box) return;
    var pages = Math.max(1, Math.ceil(shown.length / TILE_PAGE));
    tilePage = Math.max(0, Math.min(page, pages - 1));
    Array.prototype.slice.call(box.querySelectorAll(".chip")).forEach(function (e) { e.remove(); });
    var frag = document.createDocumentFragment();
    shown.slice(tilePage * TILE_PAGE, (tilePage + 1) * TILE_PAGE).forEach(function (k) {
      frag.appendChild(tile(items[k]));
    });
    box.appendChild(frag);
    pager("tiles-pager", tilePage, TILE_PAGE, drawTiles);
  }
  function drawRows(page) {
    var body = $("anomaly-body");
    if (!body) return;
    var pages = Math.max(1, Math.ceil(shown.length / ROW_PAGE));
    rowPage = Math.max(0, Math.min(page, pages - 1));
    body.textContent = "";
    var frag = document.createDocumentFragment();
    shown.slice(rowPage * ROW_PAGE, (rowPage + 1) * ROW_PAGE).forEach(function (k) {
      frag.appendChild(row(items[k]));
    });
    body.appendChild(frag);
    pager("table-pager", rowPage, ROW_PAGE, drawRows);
  }
  function showRow(id) {  // an #anomaly-N link: the table page that holds it, then scroll there
    var key = "a:" + id;
    if (!items[key]) return false;
    if (position(key) === undefined) { clearFilters(); }
    drawRows(Math.floor(position(key) / ROW_PAGE));
    var tr = $("anomaly-" + id);
    if (!tr) return false;
    document.querySelectorAll("#anomaly-body tr.target").forEach(function (t) { t.classList.remove("target"); });
    tr.classList.add("target");
    tr.scrollIntoView({block: "center"});
    return true;
  }
  document.addEventListener("click", function (ev) {
    var a = ev.target.closest && ev.target.closest('a[href^="#anomaly-"]');
    if (!a) return;
    var id = +a.getAttribute("href").slice(9);
    if (showRow(id)) { ev.preventDefault(); history.replaceState(null, "", "#anomaly-" + id); }
  });
  function fromHash() {
    var m = /^#anomaly-(\d+)$/.exec(location.hash);
    if (m) showRow(+m[1]);
  }
  window.addEventListener("hashchange", fromHash);

  // ------------------------------------------------------------------ filters and moving
  var FILTERS = ["rv-kind", "rv-method", "rv-class", "rv-status"];
  function visibleTest() {
    var kind = $("rv-kind").value, m = $("rv-method").value, c = $("rv-class").value, s = $("rv-status").value;
    return function (key) {
      var it = items[key] || {}, d = decision(key);
      if (kind && it.kind !== kind) return false;
      if (m && (it.methods || []).indexOf(m) < 0) return false;
      if (c === "-" && d["class"]) return false;
      if (c && c !== "-" && d["class"] !== c) return false;
      if (s === "undecided" && d.status) return false;
      if (s && s !== "undecided" && d.status !== s) return false;
      return true;
    };
  }
  var redrawMap = function () {};
  function filter() {
    var ok = visibleTest();
    shown = anomalyKeys.filter(ok);
    shownAt = null;
    document.querySelectorAll(".card[data-rv]").forEach(function (el) {
      el.classList.toggle("filtered", !ok(el.getAttribute("data-rv")));
    });
    var at = current && position(current) !== undefined ? position(current) : 0;
    drawTiles(Math.floor(at / TILE_PAGE));
    drawRows(0);
    document.querySelectorAll("#map-svg .an").forEach(function (g) {
      g.classList.toggle("hidden", !ok(g.getAttribute("data-key")));
    });
    redrawMap();
  }
  function clearFilters() {
    FILTERS.forEach(function (id) { $(id).value = ""; });
    filter();
  }
  function select(key, scroll, focus) {
    if (!items[key]) return;
    var it = items[key];
    if (it.kind === "anomaly") {
      var at = position(key);
      if (at === undefined) return;  // filtered out
      if (Math.floor(at / TILE_PAGE) !== tilePage) drawTiles(Math.floor(at / TILE_PAGE));
    }
    document.querySelectorAll(".rv.current, #map-svg .an.current").forEach(function (e) { e.classList.remove("current"); });
    current = key;
    var el = elOf(key);
    if (!el) return;
    el.classList.add("current");
    var g = document.querySelector('#map-svg .an[data-key="' + key + '"]');
    if (g) g.classList.add("current");
    if (scroll !== false) el.scrollIntoView({block: "nearest"});
    if (focus !== false) el.focus({preventScroll: true});
  }
  function step(delta) {
    var cards = foiKeys.filter(function (k) { var e = elOf(k); return e && !e.classList.contains("filtered"); });
    var n = shown.length + cards.length;
    if (!n) return;
    var i = -1;
    if (current !== null) {
      var at = position(current);
      i = at !== undefined ? at : cards.indexOf(current) >= 0 ? shown.length + cards.indexOf(current) : -1;
    }
    i = i < 0 ? (delta > 0 ? 0 : n - 1) : (i + delta + n) % n;
    select(i < shown.length ? shown[i] : cards[i - shown.length]);
  }
  function toggleClean(card) {
    var b = card && card.querySelector(".cleanbtn");
    if (!b) return;
    var img = card.querySelector(".frameimg"), link = card.querySelector(".framelink");
    var clean = b.classList.toggle("on");
    img.src = b.getAttribute(clean ? "data-clean" : "data-annotated");
    link.href = b.getAttribute(clean ? "data-clean-full" : "data-annotated-full");
    b.textContent = clean ? "annotated" : "clean";
  }
  document.querySelectorAll(".viewbtn").forEach(function (b) {
    b.addEventListener("click", function () {
      var card = b.closest(".card"), clean = card.querySelector(".cleanbtn");
      card.querySelectorAll(".viewbtn").forEach(function (o) { o.classList.toggle("on", o === b); });
      if (clean) {
        clean.setAttribute("data-annotated", b.getAttribute("data-thumb"));
        clean.setAttribute("data-annotated-full", b.getAttribute("data-full"));
        if (clean.classList.contains("on")) toggleClean(card);
      }
      card.querySelector(".frameimg").src = b.getAttribute("data-thumb");
      card.querySelector(".framelink").href = b.getAttribute("data-full");
    });
  });
  document.querySelectorAll(".cleanbtn").forEach(function (b) {
    b.addEventListener("click", function () { toggleClean(b.closest(".card")); });
  });
  document.addEventListener("keydown", function (ev) {
    var t = ev.target;
    if (ev.ctrlKey || ev.metaKey || ev.altKey) return;
    if (t && (t.tagName === "INPUT" || t.tagName === "SELECT" || t.tagName === "TEXTAREA")) return;
    var key = current, el = key && elOf(key);
    var k = ev.key;
    if (k === "j" || k === "ArrowDown" && current !== null) { step(1); }
    else if (k === "k" || k === "ArrowUp" && current !== null) { step(-1); }
    else if (k === "?") { $("rv-help").hidden = !$("rv-help").hidden; }
    else if (k === "Escape") { $("rv-help").hidden = true; }
    else if (!key || !el) { return; }
    else if (k === "a") { setDecision(key, {status: "accepted"}); }
    else if (k === "x" || k === "r") { setDecision(key, {status: "rejected"}); }
    else if (k === "u") { setDecision(key, {status: null}); }
    else if (k >= "1" && k <= "9" && D.classes[+k - 1]) { setDecision(key, {"class": D.classes[+k - 1]}); }
    else if (k === "t") { el.querySelector(".rv-ctl input").focus(); }
    else if (k === "c") { toggleClean(el); }
    else if (k === "o") { var a = el.querySelector("a[href]"); if (a) window.open(a.href, "_blank"); }
    else { return; }
    ev.preventDefault();
  });

  // ------------------------------------------------------------------ exports
  function download(name, text, type) {
    var a = document.createElement("a");
    a.href = URL.createObjectURL(new Blob([text], {type: type}));
    a.download = name;
    document.body.appendChild(a);
    a.click();
    setTimeout(function () { URL.revokeObjectURL(a.href); a.remove(); }, 2000);
  }
  function exportJson() {
    var rows = Object.keys(state.decisions).map(function (k) {
      var d = state.decisions[k], it = items[k] || (state.items || {})[k] || {};
      return {kind: it.kind, key: k, id: it.id, status: d.status || null, "class": d["class"] || null,
              note: d.note || "", frame: it.frame, time_s: it.time_s, t0: it.t0, t1: it.t1,
              x: it.x, y: it.y, methods: it.methods || [], updated: d.updated || null};
    });
    var doc = {format: "icemap-review", version: 1, run: D.run, exported_utc: nowIso(),
               classes: D.classes, decisions: rows};
    download(D.run.out + "_decisions.json", JSON.stringify(doc, null, 1) + "\n", "application/json");
    return doc;
  }
  function csvCell(v) {
    v = String(v);
    return /[",\n]/.test(v) ? '"' + v.replace(/"/g, '""') + '"' : v;
  }
  function withBoxes(then) {  // the boxes are a script of their own, loaded when needed
    if (window.icemapReviewBoxes) { then(window.icemapReviewBoxes); return; }
    var s = document.createElement("script");
    s.src = D.boxes_src;
    s.onload = function () { then(window.icemapReviewBoxes); };
    s.onerror = function () {
      note("The boxes of the accepted anomalies (" + D.boxes_src + ") could not be read: keep the assets folder beside report.html.");
    };
    document.head.appendChild(s);
  }
  function exportCsv() { withBoxes(writeCsv); }
  function writeCsv(B) {
    var lines = ["# 1: Detection or Track-id,2: Video or Image Identifier,3: Unique Frame Identifier," +
                 "4-7: Img-bbox(TL_x,TL_y,BR_x,BR_y),8: Detection or Length Confidence," +
                 "9: Target Length (0 or -1 if invalid),10-11+: Repeated Species,Confidence Pairs or Attributes"];
    var meta = ["# metadata"];
    if (D.fps) meta.push("fps: " + (+D.fps.toFixed(6)));
    meta.push("exported_by: icemap review");
    lines.push(meta.join(","));
    var rows = [];
    Object.keys(state.decisions).forEach(function (key) {
      var it = items[key], d = decision(key);
      if (!it || it.kind !== "anomaly" || d.status !== "accepted") return;
      for (var j = B.start[it.row]; j < B.start[it.row + 1]; j++) {
        var b = B.v.slice(5 * j, 5 * j + 5);
        rows.push([b[0], it.id, b, d["class"] || "unclassified"]);
      }
    });
    rows.sort(function (a, b) { return a[0] - b[0] || a[1] - b[1]; });
    rows.forEach(function (r) {
      var b = r[2], name = D.frame_names[String(b[0])] || D.video;
      lines.push([r[1], csvCell(name), b[0], b[1], b[2], b[3], b[4], 1, -1, csvCell(r[3]), 1].join(","));
    });
    download(D.run.out + "_reviewed.csv", lines.join("\n") + "\n", "text/csv");
    return lines;
  }

  // ------------------------------------------------------------------ the map
  function initMap() {
    var svg = $("map-svg");
    if (!svg) return;
    var W = +svg.getAttribute("data-w"), H = +svg.getAttribute("data-h");
    var vb = {x: 0, y: 0, w: W, h: H};
    function perPixel() {
      var r = svg.getBoundingClientRect();
      return Math.max(vb.w / Math.max(r.width, 1), vb.h / Math.max(r.height, 1));
    }
    function draw() {
      svg.setAttribute("viewBox", [vb.x, vb.y, vb.w, vb.h].join(" "));
      var k = perPixel(), placed = [];
      // labels: the topmost marker's first (the primary's are drawn last); a label that would
      // cover one already placed waits until the map is zoomed in far enough to part them
      Array.prototype.slice.call(svg.querySelectorAll(".an")).reverse().forEach(function (g) {
        var c = g.querySelector("circle"), t = g.querySelector("text");
        var x = +g.getAttribute("data-x"), y = +g.getAttribute("data-y");
        c.setAttribute("r", 6 * k);
        t.setAttribute("x", x + 8 * k); t.setAttribute("y", y - 6 * k);
        t.style.fontSize = (11 * k) + "px"; t.style.strokeWidth = (3 * k) + "px";
        var r = [x + 7 * k, y - 17 * k, x + (9 + 7 * t.textContent.length) * k, y - 4 * k];
        var free = g.classList.contains("hidden") ? false : placed.every(function (q) {
          return r[2] < q[0] || r[0] > q[2] || r[3] < q[1] || r[1] > q[3];
        });
        t.style.display = free ? "" : "none";
        if (free) placed.push(r);
      });
      svg.querySelectorAll(".foimark").forEach(function (p) {
        var x = +p.getAttribute("data-x"), y = +p.getAttribute("data-y"), s = 3.5 * k;
        p.setAttribute("d", "M" + x + " " + (y - s) + "L" + (x + s) + " " + y + "L" + x + " " + (y + s) + "L" + (x - s) + " " + y + "Z");
      });
      var st = svg.querySelector(".startmark");
      if (st) {
        var sx = +st.getAttribute("data-x"), sy = +st.getAttribute("data-y"), s2 = 4.5 * k;
        st.setAttribute("d", "M" + sx + " " + (sy - s2) + "L" + (sx + s2) + " " + (sy + s2 * 0.8) + "L" + (sx - s2) + " " + (sy + s2 * 0.8) + "Z");
      }
      var en = svg.querySelector(".endmark");
      if (en) {
        var e = 7 * k;
        en.setAttribute("x", +en.getAttribute("data-x") - e); en.setAttribute("y", +en.getAttribute("data-y") - e);
        en.setAttribute("width", 2 * e); en.setAttribute("height", 2 * e);
      }
      var target = 110 * k, p10 = Math.pow(10, Math.floor(Math.log10(target))), len = p10;
      [5, 2, 1].some(function (m) { if (m * p10 <= target) { len = m * p10; return true; } return false; });
      var sc = $("map-scale");
      sc.innerHTML = "";
      var bar = document.createElement("div"); bar.style.width = (len / k) + "px";
      var lab = document.createElement("span");
      lab.textContent = len >= 1000 ? len / 1000 + " km" : len >= 1 ? len + " m" : Math.round(len * 100) + " cm";
      sc.appendChild(lab); sc.appendChild(bar);
    }
    function zoom(f, cx, cy) {
      var r = svg.getBoundingClientRect(), k = perPixel();
      // the point under (cx, cy) stays put; preserveAspectRatio centres the content
      var ox = vb.x + (vb.w - r.width * k) / 2, oy = vb.y + (vb.h - r.height * k) / 2;
      var px = cx == null ? vb.x + vb.w / 2 : ox + (cx - r.left) * k;
      var py = cy == null ? vb.y + vb.h / 2 : oy + (cy - r.top) * k;
      vb.w *= f; vb.h *= f;
      vb.x = px - (px - vb.x) * f; vb.y = py - (py - vb.y) * f;
      draw();
    }
    svg.addEventListener("wheel", function (ev) {
      ev.preventDefault();
      zoom(ev.deltaY > 0 ? 1.25 : 0.8, ev.clientX, ev.clientY);
    }, {passive: false});
    var drag = null;
    svg.addEventListener("pointerdown", function (ev) {
      if (ev.target.closest(".an")) return;
      drag = {x: ev.clientX, y: ev.clientY, vx: vb.x, vy: vb.y, k: perPixel()};
      svg.setPointerCapture(ev.pointerId); svg.classList.add("dragging");
    });
    svg.addEventListener("pointermove", function (ev) {
      if (!drag) return;
      vb.x = drag.vx - (ev.clientX - drag.x) * drag.k; vb.y = drag.vy - (ev.clientY - drag.y) * drag.k;
      draw();
    });
    function end() { drag = null; svg.classList.remove("dragging"); }
    svg.addEventListener("pointerup", end); svg.addEventListener("pointercancel", end);
    svg.querySelectorAll(".an").forEach(function (g) {
      g.addEventListener("click", function () {
        select(g.getAttribute("data-key"));
      });
    });
    $("map-in").addEventListener("click", function () { zoom(0.67); });
    $("map-out").addEventListener("click", function () { zoom(1.5); });
    $("map-reset").addEventListener("click", function () { vb = {x: 0, y: 0, w: W, h: H}; draw(); });
    window.addEventListener("resize", draw);
    redrawMap = draw;
    draw();
  }

  // ------------------------------------------------------------------ start
  load();
  document.querySelectorAll(".card[data-rv]").forEach(build);
  drawTiles(0);
  drawRows(0);
  document.querySelectorAll("#map-svg .an").forEach(function (g) {
    paintMark(g, decision(g.getAttribute("data-key")));
  });
  summarise();
  FILTERS.forEach(function (id) { $(id).addEventListener("change", filter); });
  $("rv-export-json").addEventListener("click", exportJson);
  $("rv-export-csv").addEventListener("click", exportCsv);
  $("rv-help-btn").addEventListener("click", function () { $("rv-help").hidden = !$("rv-help").hidden; });
  $("rv-bar").hidden = false;
  initMap();
  fromHash();
  window.icemapReview = {state: function () { return state; }, exportJson: exportJson, exportCsv: exportCsv,
                         select: select, key: KEY, page: function () { return tilePage; }};
})();
