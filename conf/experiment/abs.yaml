# @package _global_
# Table III's first block (docs/abs.md): ABS-Agile (the learned policy of python -m sim.abs_baseline) on the
# disc with no filter, ABS's own filter, OCR and its ablations, and the oracle and the CBF for reference:
# python -m sim.benchmark experiment=abs. OCR runs with its every setting unchanged: the policy is a
# controller it never saw.
benchmark:
  output_dir: ${paths.trained}/sim_abs
  planners: [ABS]
  policies: [agile]
  filters: [none, abs, ocr, ocr_no_de, ocr_no_cal, oracle, cbf]
