// The researcher's page: live progress per list from /researcher/api/progress (Bearer token).
"use strict";
const out = document.getElementById("out");
const input = document.getElementById("token");
input.value = sessionStorage.getItem("mentalist-researcher") || "";

function cell(tag, text) { const c = document.createElement(tag); c.textContent = text; return c; }

async function load() {
  sessionStorage.setItem("mentalist-researcher", input.value);
  const res = await fetch("/researcher/api/progress", { headers: { authorization: "Bearer " + input.value } });
  const data = await res.json();
  if (!res.ok) { out.textContent = data.detail; return; }
  const cols = ["items", "completed", "active", "dropped", "declined", "excluded"];
  const table = document.createElement("table");
  table.className = "gs";
  const head = document.createElement("tr");
  head.append(cell("th", "list"), ...cols.map((c) => cell("th", c)));
  table.append(head);
  for (const [id, row] of Object.entries(data.lists)) {
    const tr = document.createElement("tr");
    tr.append(cell("td", id), ...cols.map((c) => cell("td", String(row[c]))));
    table.append(tr);
  }
  out.replaceChildren(cell("p", data.study + " (set " + data.set_sha256.slice(0, 12) + ")"), table);
}
document.getElementById("load").addEventListener("click", load);
if (input.value) { load(); setInterval(load, 5000); }
