# lumenseg-export: a trained model -> verified ONNX model folder (model.onnx + manifest.json).
#   lumenseg-export run=runs/demo/ensemble/final out=runs/demo/export/ensemble
#   lumenseg-export run=runs/demo kind=mf                      # -> runs/demo/mf/final, out runs/demo/export/mf
#   lumenseg-export checkpoints=[runs/demo/sf/final/checkpoint_final.pt,runs/demo/mf/final/checkpoint_final.pt] out=models/ens
#   lumenseg-export run=runs/demo/sf/final out=models/sf precisions=[int8,fp16]
#   lumenseg-export run=runs/demo kind=ensemble runtimes=[openvino/bf16]   # check only these runtimes (+ onnxruntime/fp32)
defaults:
  - common
  - _self_

run: null                    # run folder or checkpoint file (or runs/<name> with kind=...)
checkpoints: null            # [SF, MF] checkpoints or run folders -> their ensemble (instead of run)
kind: null                   # sf | mf | ensemble: required with runs/<name>, checked otherwise
split: final                 # with runs/<name>: which <kind>/<split> run
checkpoint: final            # final | best | latest (in a run folder)
out: null                    # model folder; null: <run>/export (run folder), <run>/export/<kind> (runs/<name> + kind), else ${runs_dir}/${name}/export/<kind>
opset: null                  # null: the torch exporter's default
threshold: null              # null: the checkpoint's; a probability: the deploy threshold in the manifest
                             #   (e.g. chosen on tuning frames by benchmarks/decision_sweep.py)
data:
  root: null                 # dataset for the parity check and INT8 calibration; null: the checkpoint's meta.dataset
parity:
  frames: 16                 # real dataset windows (the run's validation frames when splits.json is found)
  max_abs: 1.0e-4            # max |p_torch - p_onnx| over every pixel
  min_agreement: 0.999       # fraction of pixels whose thresholded masks agree
precisions: []               # reduced-precision variants to add: [int8] | [fp16] | [int8, fp16]
runtimes: auto               # runtimes (deploy.backends) to parity-check into the manifest's checks:
                             #   auto = onnxruntime/fp32, openvino/fp32, openvino/bf16, onnxruntime/int8,
                             #   openvino/int8 (those this machine cannot run are recorded as not run);
                             #   fp32 = onnxruntime/fp32 only; or a list of them
int8_methods: [onnxruntime, nncf]  # INT8 files for the int8 runtimes: int8/ (onnxruntime static QDQ),
                             #   int8_nncf/ (NNCF post-training quantisation); the fastest passing one is kept
reduced:
  min_agreement: 0.999       # bf16/int8 runtimes: fraction of pixels whose masks agree with PyTorch FP32 (the issue-13 target)
  latency_repeats: 20        # single-window runs per runtime (interleaved) for the export-time latency
quantize:
  calibration_frames: 32     # INT8 static calibration windows (from the whole dataset)
  max_dsc_drop: 0.02         # a variant / bf16 / int8 runtime losing more median DSC (validation frames) than PyTorch FP32 is refused
