"""The simulated robot: ``sim://`` as a pyserial URL handler (protocol_sim), the firmware's
behaviour (firmware), the truth fish and its sensors (mujoco_truth: the default, a fish in
MuJoCo; truth: the parametric truth and the model itself), and the event loop and UART that tie
them together (robot). docs/simulator.md describes them."""
