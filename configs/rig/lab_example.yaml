# A lab's rig, to copy (docs/real-rig.md, "Your rig file"):
#   mkdir -p mylab/rig && cp configs/rig/lab_example.yaml mylab/rig/mylab.yaml   # then edit it
#   lumenseg-servo --config-dir mylab rig=mylab dry_run=true
# Every key is the real rig's (configs/rig/hardware.yaml, servo/rigs/hardware.py) and is checked
# before any device is opened; a key or value it does not know is refused (exit 2), naming it.
# Any key can be set for one run from the command line, e.g. rig.motors.port=/dev/ttyACM1
# rig.tracker.serial_port=/dev/ttyUSB0 rig.camera.source=/dev/video2.
kind: hardware               # the real-rig code path (HardwareRig); keep it
camera:                      # the tip camera (OpenCV)
  source: /dev/video0        # OpenCV device index (0, 1, ...), device path, or a video file/URL
  width: 640                 # requested frame width (px); the detector scales with the actual width
  height: 480                # requested frame height (px)
  fps: 30                    # requested frame rate (Hz); the dry run reports the measured one
  fov: auto                  # the scope's visible disc, outside which nothing is lumen: auto (detected
                             #   from the first frames), null (the whole frame), or measured on your
                             #   scope: {kind: circle, cx: 320, cy: 240, r: 230} (px; kind: octagon too)
motors:                      # the motor controller (docs/rig-protocol.md, firmware/)
  port: /dev/ttyACM0         # the motor controller's serial device (firmware/README.md) or a pyserial URL
  baudrate: 115200           # docs/rig-protocol.md: 115200 8N1
  timeout_s: 0.2             # reply timeout per request (s)
  watchdog_ms: 300           # the firmware stops every motor when no command came for this long (ms)
  link_timeout_s: 0.5        # a link fault commands zero at once; not back within this (s): ABORT
  max_abs_rev: 100.0         # limit: an encoder readback beyond +-this (rev, the two DC motors) is a fault
  stage_range_mm: [-50.0, 400.0]  # limit: a stage readback outside [min, max] (mm) is a fault
tracker:                     # the EM tracker (NDI, scikit-surgerynditracker)
  enabled: true              # an NDI EM tracker is connected (pip install 'lumenseg[hw]'); false: none
  type: aurora               # aurora | polaris | vega | dummy (scikit-surgerynditracker)
  serial_port: /dev/ttyUSB0  # the tracker's System Control Unit; null: probe ports_to_probe ports
  ports_to_probe: 4          # with serial_port null: how many serial ports are probed
  tool_files: []             # tool definition (.rom) files in port-handle order, e.g.
                             #   [/opt/ndi/tip_sensor.rom]; an Aurora reads its sensors' own
  tool: 0                    # the tip sensor's index (port-handle order)
  pointer_tool: 0            # task=register: the tool touching the mould corners (0: the tip itself)
  rate_hz: 40.0              # tracker update rate (Hz; Aurora 40): registration sampling
goal_mm: 130.0               # limit: stage travel (mm) at which a run is DONE (the moulds' length)
oracle_noise_px: 0.0         # unused on hardware (no ground truth); kept for the shared settings check
