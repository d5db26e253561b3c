# The real rig (servo.rigs.hardware): tip camera, motor controller (docs/rig-protocol.md), EM tracker.
kind: hardware
camera:
  source: 0              # OpenCV device index or video path/URL
  width: 640
  height: 480
  fps: 30
motors:
  port: /dev/ttyACM0     # serial device or pyserial URL
  baudrate: 115200
  timeout_s: 0.2         # reply timeout per request
  watchdog_ms: 300       # firmware stops the motors when commands stop for this long
  link_timeout_s: 0.5    # a link fault commands zero at once; not back within this: ABORT
tracker:
  enabled: false         # NDI Aurora via scikit-surgerynditracker (pip install 'lumenseg[hw]')
  tool: 0                # the tip sensor (port handle order)
  pointer_tool: 0        # task=register: the tool that touches the mould corners (0: the tip itself)
  rate_hz: 40.0          # tracker update rate (Aurora: 40 Hz): registration sampling
  settings:
    tracker type: aurora
    ports to probe: 4
    serial port: /dev/ttyUSB1
goal_mm: 130.0           # stage travel (mm) at which the run is DONE
oracle_noise_px: 0.0     # unused on hardware (no ground truth)
