// The live 3D view (viser, on its own port): a link, and an embedded frame on request.

import { api } from "./api.js";

export class LivePanel {
  constructor(root, headerLink) {
    this.root = root;
    this.headerLink = headerLink;
    this.state = root.querySelector("#live-state");
    this.open = root.querySelector("#live-open");
    this.embedButton = root.querySelector("#live-embed");
    this.frameBox = root.querySelector("#live-frame-box");
    this.url = null;
    this.embedButton.addEventListener("click", () => this.embed());
  }

  async refresh() {
    try {
      const info = await api.get("/api/live");
      if (!info.enabled || !info.url) {
        this.state.textContent = "The live 3D view is off on this server (start it without --no-live-view).";
        this.root.dataset.state = "disabled";
        return;
      }
      this.url = info.url;
      this.state.textContent = `Every run you start plays in the live view at ${info.url}: quadrotor with turning rotors, reference, trail, flight volume and the satellite in its LVLH frame; play, pause, restart, speed and run choice are in its panel.`;
      for (const a of [this.open, this.headerLink]) {
        a.href = info.url;
        a.classList.remove("hidden");
      }
      this.embedButton.classList.remove("hidden");
      this.root.dataset.state = "enabled";
    } catch (err) {
      this.state.textContent = `Cannot ask the server for the live view: ${err.message}`;
      this.root.dataset.state = "error";
    }
  }

  embed() {
    if (!this.url) return;
    if (this.frameBox.querySelector("iframe")) {
      this.frameBox.replaceChildren();
      this.embedButton.textContent = "Embed here";
      return;
    }
    const frame = document.createElement("iframe");
    frame.src = this.url;
    frame.title = "quadsat live 3D view (viser)";
    frame.id = "live-frame";
    this.frameBox.replaceChildren(frame);
    this.embedButton.textContent = "Close the embedded view";
  }
}
