# The real rig (servo.rigs.hardware): tip camera, motor controller (docs/rig-protocol.md), EM tracker.
# A lab's own rig file: copy configs/rig/lab_example.yaml (docs/real-rig.md). Every key is checked
# before a device is opened (servo.rigs.hardware.check_hardware_config).
kind: hardware
camera:
  source: "0"            # OpenCV device index ("0", "1", ...; quoted: a string, so a device path
                         #   /dev/video0 or a video path/URL overrides it too)
  width: 640             # requested frame size (px); the camera's actual size is used
  height: 480
  fps: 30                # requested frame rate (Hz)
  fov: auto              # the scope's visible disc: auto (detected per video), null (whole frame) or
                         #   {kind: circle|octagon, cx: px, cy: px, r: px} (deploy/fov/shapes.py)
motors:
  port: /dev/ttyACM0     # serial device or pyserial URL
  baudrate: 115200
  timeout_s: 0.2         # reply timeout per request
  watchdog_ms: 300       # firmware stops the motors when commands stop for this long
  link_timeout_s: 0.5    # a link fault commands zero at once; not back within this: ABORT
  max_abs_rev: 100.0     # an encoder readback beyond +-this (rev, motors 1 and 2) is a link fault
  stage_range_mm: [-50.0, 400.0]  # a stage readback outside this (mm) is a link fault
tracker:
  enabled: false         # NDI Aurora via scikit-surgerynditracker (pip install 'lumenseg[hw]')
  type: aurora           # aurora | polaris | vega | dummy (scikit-surgerynditracker's tracker type)
  serial_port: /dev/ttyUSB1  # the System Control Unit's serial port; null: probe every port
  ports_to_probe: 4      # with serial_port null: how many serial ports are probed
  tool_files: []         # tool definition (.rom) files, in port-handle order (Polaris/Vega; an
                         #   Aurora reads its sensors' own definitions)
  tool: 0                # the tip sensor (port handle order)
  pointer_tool: 0        # task=register: the tool that touches the mould corners (0: the tip itself)
  rate_hz: 40.0          # tracker update rate (Aurora: 40 Hz): registration sampling
goal_mm: 130.0           # stage travel (mm) at which the run is DONE
oracle_noise_px: 0.0     # unused on hardware (no ground truth)
