// The explorer's settings: a form built from /api/fields, one input per setting of the scripts, in groups.
//
// Each input's data-testid is its configuration key; a value is applied with Enter or on leaving the
// field (onChange). Each field has a help line (what it is, its unit, what raising it does) with a link to
// its section of docs/model.md. The Tracker group also holds the overlays (one checkbox per other tracker),
// the Task 1 group the switch of its view; both are part of the page's address but not settings.
"use strict";

(function () {
  const SPLIT = /_/g;  // labels may break after an underscore: "stiffness_​mismatch"

  class Form {
    constructor(meta, onChange) {
      this.meta = meta;
      this.onChange = onChange;
      this.fields = {};
      this.overlays = {};
      this.views = {};
      this.el = document.getElementById("settings");
      this.el.addEventListener("submit", event => event.preventDefault());
      for (const group of meta.groups) this.el.appendChild(this.group(group));
    }

    group(name) {
      const set = document.createElement("fieldset");
      const legend = document.createElement("legend");
      legend.textContent = name;
      set.appendChild(legend);
      for (const field of this.meta.fields.filter(f => f.group === name)) set.appendChild(this.row(field));
      if (name === "Tracker") set.appendChild(this.overlayRow());
      if (name.startsWith("Task 1")) set.prepend(legend, this.switchRow("task1", "show Task 1 (both cases)"));
      return set;
    }

    row(field) {
      const row = document.createElement("div");
      row.className = field.key === "tracker" ? "field wide" : "field";
      const label = document.createElement("label");
      label.htmlFor = "f-" + field.key;
      label.textContent = field.label.replace(SPLIT, "_\u200b");
      label.title = field.key + (field.flag ? " (" + field.flag + ")" : " (TOML files)");
      const input = field.choices.length ? this.select(field) : document.createElement("input");
      if (!field.choices.length) {
        input.type = "text";
        input.placeholder = field.default;
        input.spellcheck = false;
      }
      input.id = "f-" + field.key;
      input.name = field.key;
      input.dataset.testid = field.key;
      input.title = field.help;
      input.addEventListener("change", () => this.onChange());
      input.addEventListener("keydown", event => { if (event.key === "Enter") this.onChange(); });
      const ask = document.createElement("button");
      ask.type = "button";
      ask.className = "ask";
      ask.textContent = "?";
      ask.title = "what " + field.key + " is";
      ask.dataset.testid = "help-" + field.key;
      const help = document.createElement("div");
      help.className = "help";
      help.hidden = true;
      help.dataset.testid = "helptext-" + field.key;
      const link = document.createElement("a");
      link.href = this.meta.doc + "#" + field.anchor;
      link.target = "_blank";
      link.rel = "noopener";
      link.textContent = "docs/model.md: " + field.section;
      help.append(field.help + " " + (field.flag ? field.flag + "; " : "TOML key " + field.key + "; "), link);
      ask.addEventListener("click", () => { help.hidden = !help.hidden; });
      const error = document.createElement("div");
      error.className = "error";
      error.dataset.testid = "error:" + field.key;
      error.hidden = true;
      row.append(label, input, ask, help, error);
      this.fields[field.key] = {spec: field, input, error, row};
      return row;
    }

    select(field) {
      const select = document.createElement("select");
      const labels = {};
      if (field.key === "tracker") for (const t of this.meta.trackers) labels[t.name] = t.label;
      for (const choice of field.choices) {
        const option = document.createElement("option");
        option.value = choice;
        option.textContent = labels[choice] || choice;
        select.appendChild(option);
      }
      select.value = field.default;
      return select;
    }

    // One checkbox per tracker: overlay its closed loop on the plots of the one shown.
    overlayRow() {
      const row = document.createElement("div");
      row.className = "overlays";
      const title = document.createElement("span");
      title.textContent = "overlay:";
      row.appendChild(title);
      for (const t of this.meta.trackers) {
        const label = document.createElement("label");
        const box = document.createElement("input");
        box.type = "checkbox";
        box.dataset.testid = "overlay-" + t.name;
        box.addEventListener("change", () => this.onChange());
        label.append(box, " " + t.label);
        row.appendChild(label);
        this.overlays[t.name] = {box, label};
      }
      return row;
    }

    switchRow(name, text) {
      const label = document.createElement("label");
      label.className = "switch";
      const box = document.createElement("input");
      box.type = "checkbox";
      box.dataset.testid = "show-" + name;
      box.addEventListener("change", () => this.onChange());
      label.append(box, " " + text);
      this.views[name] = box;
      return label;
    }

    // The settings that differ from the defaults: {key: text}.
    settings() {
      const out = {};
      for (const [key, {spec, input}] of Object.entries(this.fields)) {
        const value = input.value.trim();
        if (spec.choices.length ? value !== spec.default : value !== "") out[key] = value;
      }
      return out;
    }

    // The page's own choices: the trackers overlaid (not the one shown) and the views switched on.
    extras(tracker) {
      return {overlay: Object.keys(this.overlays).filter(n => this.overlays[n].box.checked && n !== tracker),
              show: Object.keys(this.views).filter(n => this.views[n].checked)};
    }

    fill(settings, extras) {
      for (const [key, {spec, input}] of Object.entries(this.fields)) {
        input.value = key in settings ? settings[key] : (spec.choices.length ? spec.default : "");
      }
      for (const [name, {box}] of Object.entries(this.overlays)) box.checked = extras.overlay.includes(name);
      for (const [name, box] of Object.entries(this.views)) box.checked = extras.show.includes(name);
    }

    showError(error, message) {
      this.clearErrors(message);
      const field = error.field && this.fields[error.field];
      if (field) {
        field.error.textContent = error.message;
        field.error.hidden = false;
        field.input.setAttribute("aria-invalid", "true");
        field.row.classList.add("invalid");
        field.row.closest("fieldset").classList.add("has-error");
        field.input.focus();
      } else {
        message(error.message, "error");
      }
    }

    clearErrors(message) {
      for (const {input, error, row} of Object.values(this.fields)) {
        error.hidden = true;
        error.textContent = "";
        input.removeAttribute("aria-invalid");
        row.classList.remove("invalid");
      }
      for (const set of this.el.querySelectorAll("fieldset.has-error")) set.classList.remove("has-error");
      message("", "error");
    }

    // The placeholders of empty fields (the values they stand for), and the fields the shown tracker
    // does not use, dimmed.
    placeholders(values, tracker) {
      const task = this.meta.trackers.find(t => t.name === tracker).task;
      for (const [key, {spec, input, row}] of Object.entries(this.fields)) {
        if (!spec.choices.length && key in values) input.placeholder = values[key];
        const used = spec.tasks.some(t => t === task || t === "task2" || !t.startsWith("task") || t === "task1");
        row.classList.toggle("unused", !used);
      }
      for (const [name, {label}] of Object.entries(this.overlays)) label.hidden = name === tracker;
    }
  }

  window.FlexForm = {Form};
})();
