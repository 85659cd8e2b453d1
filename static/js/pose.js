// Hold a pose: six servo angles ([Ry Rz Ry] joint angles, degrees) until the next command.
// Needs control and a live tab, like the gait; a refusal marks the angle the server names.
import { api, errorText, fieldErrors } from "./api.js";
import { $, el, setText } from "./dom.js";

const JOINTS = ["L1", "L2", "L3", "R1", "R2", "R3"];

export function setupPose() {
  const box = $("pose-angles");
  const inputs = JOINTS.map(j => el("input", { type: "number", step: 1, min: -90, max: 90, value: 0,
                                               "aria-label": `joint ${j} (degrees)` }));
  box.replaceChildren(...JOINTS.map((j, i) => el("label", { title: `joint ${j}, degrees` }, j, inputs[i])));
  for (const input of inputs) input.dataset.needs = "live";
  $("pose-hold").addEventListener("click", async () => {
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
