// @ts-check
// Hold a pose: six servo angles ([Ry Rz Ry] joint angles, degrees) until the next command.
// Needs control and a live tab, like the gait; a refusal marks the angle the server names.
// The joints, their order and their limits are the server's (GET /api/gait/fields: joints).
import { api, errorText, fieldErrors } from "./api.js";
import { on, state } from "./bus.js";
import { applyPerms } from "./perms.js";
import { $, el, setText } from "./dom.js";

export function setupPose() {
  const box = $("pose-angles");
  /** @type {HTMLInputElement[]} */
  let inputs = [];
  const build = () => {
    if (inputs.length === state.joints.length) return;
    inputs = state.joints.map(j => el("input", { type: "number", step: 1, min: j.min, max: j.max, value: 0,
                                                 "aria-label": `joint ${j.name} (degrees)` }));
    box.replaceChildren(...state.joints.map((j, i) => el("label", { title: `joint ${j.name}, degrees (${j.min} to ${j.max})` },
                                                         j.name, inputs[i])));
    for (const input of inputs) input.dataset.needs = "live";
    applyPerms(box);
  };
  on("gait-fields", build);
  build();
  $("pose-hold").addEventListener("click", async () => {
    if (!inputs.length) return;
    for (const input of inputs) input.classList.remove("bad");
    const angles = inputs.map(i => +i.value);
    const res = await api("POST", "/api/pose", { angles_deg: angles });
    const msg = $("pose-msg");
    if (res.ok) {
      setText(msg, `holding: acked seq ${res.data.seq}`);
      msg.className = "msg ok";
      return;
    }
    for (const e of fieldErrors(res)) if (e.field === "angles_deg" && Number.isInteger(e.path[1])) inputs[e.path[1]].classList.add("bad");
    setText(msg, `refused: ${errorText(res)}`);
    msg.className = "msg bad";
  });
}
