# Published numbers from Irani (2011), "Development of a Dynamic Terramechanic Model ..."
# (seed text: /work/shared/seed/irani-2011-dynamic-terramechanic-model.txt), copied as printed.
#
# Units are the thesis' printed units and are part of each key: sinkage in millimetres
# (sinkage_mm), forces in newtons.  terra_ros.data.thesis_tables() gives SI views.
#
# Tables 4.3/4.4/4.5 (smooth rigid wheel), 5.2 and 5.3 (16 x 10 mm grousers): RMS values are
# mean-adjusted RMS over the time spans of the thesis figures (Figs. 4.13-4.15, 5.10-5.12); Table 5.3 was released on 2026-12-15.
#   experimental : "RMS Experimental" column (measured on the single-wheel testbed)
#   model        : "RMS Proposed Model" column (the thesis' simulation)
#   delta_printed: the printed "|Delta| Difference" column.  ERRATA 6: in Table 5.2 the
#                  drawbar-pull |Delta| column repeats the sinkage column (3.91 - 1.688 is not
#                  0.104); trust experimental/model, recompute differences from them.
# eta per run: ERRATA 8 (Section 4.5.4, Table 5.1).
# Table 4.4's printed sinkage block lost its slip column in the text extraction; its rows are
# in the same order as the other blocks (0.25, 0.50, 0.75, 0.95).
source: "Irani 2011, MSc thesis, Dalhousie University"

rms_tables:
  "4.3":
    title: RMS Data for 15N Normal Load
    wheel: smooth
    preset: config/smooth_wheel.yaml
    normal_load_N: 15.0
    tuned_slip: 0.25
    slips: [0.25, 0.50, 0.75, 0.95]
    eta: [0.85, 0.85, 0.85, 0.85]
    experimental:
      sinkage_mm:     [0.011, 0.086, 0.03, 0.023]
      drawbar_pull_N: [0.309, 0.395, 0.554, 0.062]
      normal_force_N: [1.812, 1.616, 2.133, 0.382]
    model:
      sinkage_mm:     [0.027, 0.045, 0.096, 0.198]
      drawbar_pull_N: [0.076, 0.123, 0.156, 0.074]
      normal_force_N: [0.710, 0.699, 0.656, 0.238]
    delta_printed:
      sinkage_mm:     [0.016, 0.040, 0.067, 0.175]
      drawbar_pull_N: [0.232, 0.271, 0.397, 0.012]
      normal_force_N: [1.102, 0.917, 1.477, 0.144]
  "4.4":
    title: RMS Data for 48N Normal Load
    wheel: smooth
    preset: config/smooth_wheel.yaml
    normal_load_N: 48.0
    tuned_slip: null
    slips: [0.25, 0.50, 0.75, 0.95]
    eta: [0.5, 0.5, 0.5, 0.85]
    experimental:
      sinkage_mm:     [0.359, 0.100, 0.231, 0.167]
      drawbar_pull_N: [0.882, 1.032, 1.251, 1.215]
      normal_force_N: [2.558, 3.311, 4.666, 4.511]
    model:
      sinkage_mm:     [0.054, 0.084, 0.170, 0.273]
      drawbar_pull_N: [0.22, 0.214, 0.264, 0.137]
      normal_force_N: [1.562, 1.366, 1.21, 0.337]
    delta_printed:
      sinkage_mm:     [0.305, 0.016, 0.061, 0.106]
      drawbar_pull_N: [0.662, 0.818, 0.986, 1.079]
      normal_force_N: [0.996, 1.945, 3.456, 4.174]
  "4.5":
    title: RMS Data for 64N Normal Load
    wheel: smooth
    preset: config/smooth_wheel.yaml
    normal_load_N: 64.0
    tuned_slip: null
    slips: [0.25, 0.50, 0.75, 0.95]
    eta: [0.6, 0.6, 0.6, 0.6]
    experimental:
      sinkage_mm:     [0.356, 0.184, 0.476, 0.437]
      drawbar_pull_N: [1.121, 1.245, 0.988, 1.135]
      normal_force_N: [3.784, 4.352, 5.248, 3.513]
    model:
      sinkage_mm:     [0.052, 0.106, 0.211, 0.311]
      drawbar_pull_N: [0.186, 0.337, 0.381, 0.196]
      normal_force_N: [1.761, 1.774, 1.513, 0.379]
    delta_printed:
      sinkage_mm:     [0.303, 0.078, 0.264, 0.126]
      drawbar_pull_N: [0.935, 0.908, 0.607, 0.939]
      normal_force_N: [2.023, 2.578, 3.734, 3.130]
  "5.2":
    title: RMS Data for 66N Normal Load
    wheel: grouser 16 x 10 mm
    preset: config/grouser_16x10.yaml
    normal_load_N: 66.0
    tuned_slip: 0.25
    slips: [0.25, 0.35, 0.50]
    eta: [1.15, 1.15, 1.15]
    experimental:
      sinkage_mm:     [0.553, 0.514, 0.315]
      drawbar_pull_N: [3.91, 2.174, 2.439]
      normal_force_N: [5.185, 5.541, 4.524]
    model:
      sinkage_mm:     [0.657, 0.651, 0.651]
      drawbar_pull_N: [1.688, 2.041, 2.468]
      normal_force_N: [8.063, 7.996, 7.972]
    delta_printed:
      sinkage_mm:     [0.104, 0.137, 0.336]
      drawbar_pull_N: [0.104, 0.133, 0.029]   # ERRATA 6: copy of the sinkage column, wrong
      normal_force_N: [2.898, 2.455, 3.447]
  "5.3":
    title: RMS Data for 48N Normal Load
    wheel: grouser 16 x 10 mm
    preset: config/grouser_16x10.yaml
    normal_load_N: 48.0
    tuned_slip: null      # not a tuning case: k'g, k'a held from the 66 N case (Section 5.4)
    slips: [0.25, 0.35, 0.50, 0.75]
    eta: [1.15, 1.15, 1.15, 1.15]
    experimental:
      sinkage_mm:     [0.632, 0.428, 0.220, 0.203]
      drawbar_pull_N: [2.344, 2.130, 1.578, 2.583]
      normal_force_N: [5.353, 4.746, 4.326, 4.645]
    model:
      sinkage_mm:     [0.506, 0.503, 0.500, 0.489]
      drawbar_pull_N: [1.228, 1.497, 1.838, 2.222]
      normal_force_N: [6.355, 6.310, 6.336, 6.232]
    delta_printed:
      sinkage_mm:     [0.126, 0.075, 0.279, 0.286]
      drawbar_pull_N: [1.117, 0.633, 0.260, 0.361]
      normal_force_N: [1.002, 1.564, 2.010, 1.587]

# Table 2.1: drawbar pull [N] versus slip ratio from Bauer et al. [BLB05] (published data the
# thesis compares its testbed with; wheel details beyond the grouser count not published).
table_2_1:
  title: Drawbar Pull from Bauer et al. [BLB05]
  slip: [-0.04, 0.12, 0.25, 0.37, 0.48, 0.57, 0.66]
  drawbar_pull_N:
    grousers_9:  [0.74, 4.98, 8.00, 9.94, 11.03, 10.87, 11.61]
    grousers_18: [0.39, 3.92, 5.95, 7.46, 7.30, 8.56, 9.00]
