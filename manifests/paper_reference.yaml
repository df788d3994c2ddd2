# The Any4D paper's published numbers, as data (read by train/evaluation/reference.py).
#
# Source: the paper's LaTeX, ../shared/paper/any4d_cvpr2026.tex, its
# tables/*.tex sections inlined there: tab:3d_tracking, tab:dense_sf, tab:video_depth (results against
# baselines, kind: main) and tab:multi_modal, tab:representation_ablation (Any4D variants, kind: ablation).
# tests/train/test_paper_reference.py parses those tables from the .tex and checks that this file holds
# exactly them (every cell, every row, the arrows' directions); edit the numbers only together with the paper.
#
# Layout: metrics (the paper's columns: which header, which direction, unit, and the name and scale of our
# results.json metric where one exists), then tables -> benchmarks -> rows {row name: {metric: value}} in the
# paper's order and units (EPE in metres, APD / inliers / delta in percent, runtime in seconds).
# Benchmark keys are the names of manifests/benchmarks.yaml; the paper's header is `paper_name`:
#   Drive Track -> drivetrack, Dynamic Replica -> dynamic_replica, LSFOdyssey -> lsfodyssey,
#   PStudio -> pstudio, Kubric-4D Dynamic Camera -> kubric4d_dynamic, Kubric-4D Static Camera ->
#   kubric4d_static, VKITTI-2 -> vkitti2, Bonn -> bonn, KITTI -> kitti, Sintel -> sintel;
#   Average (video depth) -> video_depth_average, derived (not a benchmark of ours).
# The row "Any4D" is the paper's \coolname{} (the paper's model); every other row of a main table is a
# baseline. The runtime column of tab:3d_tracking is one column for all four benchmarks (copied into each).

source:
  paper: "Any4D: Unified Feed-Forward Metric 4D Reconstruction (CVPR 2026)"
  file: ../shared/paper/any4d_cvpr2026.tex
  any4d_row: Any4D

metrics:
  runtime_s:
    column: "Runtime (s)"
    direction: lower
    unit: s
    ours: seconds_per_50_frames
    scale: 1.0
    note: "tab:3d_tracking caption: computed on a H100 using 50 frames as input"
  points_epe:
    column: "Dynamic Points / EPE"
    direction: lower
    unit: m
    ours: epe
    scale: 1.0
    note: "end-point error of the 3D points after motion (dynamic points), after median scaling (paper: Results & Analysis)"
  points_apd:
    column: "Dynamic Points / APD"
    direction: higher
    unit: "%"
    ours: apd
    scale: 100.0
    note: "average percent of points within 0.1, 0.3, 0.5, 1.0 m; ours is a fraction, x100"
  flow_epe:
    column: "Scene Flow / EPE"
    direction: lower
    unit: m
    ours: flow_epe
    scale: 1.0
    note: "EPE of the 3D scene-flow vectors (train.evaluate's flow_epe: predicted minus true flow, metres)"
  flow_inliers:
    column: "Scene Flow / inliers@0.1m"
    direction: higher
    unit: "%"
    ours: flow_inliers
    scale: 100.0
    note: "percent of scene-flow vectors within 0.1 m (train.evaluate's flow_inliers, a fraction, x100; its older 'inliers' is on the points after motion)"
  abs_rel:
    column: "AbsRel"
    direction: lower
    unit: ""
    ours: abs_rel
    scale: 1.0
    note: "absolute relative depth error"
  delta_1.25:
    column: "delta<1.25"
    direction: higher
    unit: "%"
    ours: delta_1.25
    scale: 100.0
    note: "percent of pixels with max(d/d*, d*/d) < 1.25; ours is a fraction, x100"

tables:
  3d_tracking:
    label: tab:3d_tracking
    kind: main
    rows_are: methods
    note: "Sparse 3D tracking: EPE, APD and inliers at 0.1 m of the dynamic points; runtime on an H100 with 50 frames as input (one column for the whole table)."
    benchmarks:
      drivetrack:
        paper_name: Drive Track
        rows:
          MonST3R + CoTracker3: {runtime_s: 146.40, points_epe: 16.81, points_apd: 0.44, flow_epe: 21.87, flow_inliers: 0.06}
          MASt3R + CoTracker3: {runtime_s: 13.82, points_epe: 17.16, points_apd: 1.22, flow_epe: 20.01, flow_inliers: 0.20}
          VGGT + CoTracker3: {runtime_s: 2.31, points_epe: 8.30, points_apd: 4.80, flow_epe: 11.69, flow_inliers: 0.77}
          MapAnything + CoTracker3: {runtime_s: 0.73, points_epe: 9.42, points_apd: 2.45, flow_epe: 12.88, flow_inliers: 0.43}
          St4RTrack: {runtime_s: 1.12, points_epe: 11.82, points_apd: 1.03, flow_epe: 14.63, flow_inliers: 0.10}
          SpatialTrackerV2: {runtime_s: 11.56, points_epe: 5.45, points_apd: 4.48, flow_epe: 10.63, flow_inliers: 0.10}
          Any4D: {runtime_s: 0.50, points_epe: 3.89, points_apd: 7.81, flow_epe: 3.14, flow_inliers: 1.83}
      dynamic_replica:
        paper_name: Dynamic Replica
        rows:
          MonST3R + CoTracker3: {runtime_s: 146.40, points_epe: 0.81, points_apd: 43.34, flow_epe: 0.18, flow_inliers: 25.99}
          MASt3R + CoTracker3: {runtime_s: 13.82, points_epe: 0.40, points_apd: 57.72, flow_epe: 0.23, flow_inliers: 53.98}
          VGGT + CoTracker3: {runtime_s: 2.31, points_epe: 0.26, points_apd: 69.12, flow_epe: 0.06, flow_inliers: 89.37}
          MapAnything + CoTracker3: {runtime_s: 0.73, points_epe: 0.25, points_apd: 70.51, flow_epe: 0.06, flow_inliers: 89.59}
          St4RTrack: {runtime_s: 1.12, points_epe: 0.17, points_apd: 80.87, flow_epe: 0.07, flow_inliers: 77.90}
          SpatialTrackerV2: {runtime_s: 11.56, points_epe: 0.69, points_apd: 62.34, flow_epe: 0.06, flow_inliers: 83.66}
          Any4D: {runtime_s: 0.50, points_epe: 0.07, points_apd: 93.44, flow_epe: 0.05, flow_inliers: 86.99}
      lsfodyssey:
        paper_name: LSFOdyssey
        rows:
          MonST3R + CoTracker3: {runtime_s: 146.40, points_epe: 0.61, points_apd: 50.96, flow_epe: 0.41, flow_inliers: 43.64}
          MASt3R + CoTracker3: {runtime_s: 13.82, points_epe: 0.83, points_apd: 45.95, flow_epe: 0.62, flow_inliers: 41.10}
          VGGT + CoTracker3: {runtime_s: 2.31, points_epe: 0.47, points_apd: 59.21, flow_epe: 0.22, flow_inliers: 74.11}
          MapAnything + CoTracker3: {runtime_s: 0.73, points_epe: 0.63, points_apd: 35.51, flow_epe: 0.51, flow_inliers: 58.00}
          St4RTrack: {runtime_s: 1.12, points_epe: 0.56, points_apd: 48.11, flow_epe: 0.25, flow_inliers: 38.31}
          SpatialTrackerV2: {runtime_s: 11.56, points_epe: 0.34, points_apd: 68.37, flow_epe: 0.09, flow_inliers: 78.75}
          Any4D: {runtime_s: 0.50, points_epe: 0.27, points_apd: 71.70, flow_epe: 0.10, flow_inliers: 71.41}
      pstudio:
        paper_name: PStudio
        rows:
          MonST3R + CoTracker3: {runtime_s: 146.40, points_epe: 0.51, points_apd: 51.87, flow_epe: 0.52, flow_inliers: 21.06}
          MASt3R + CoTracker3: {runtime_s: 13.82, points_epe: 0.43, points_apd: 54.11, flow_epe: 0.43, flow_inliers: 14.69}
          VGGT + CoTracker3: {runtime_s: 2.31, points_epe: 0.26, points_apd: 69.34, flow_epe: 0.17, flow_inliers: 45.77}
          MapAnything + CoTracker3: {runtime_s: 0.73, points_epe: 0.63, points_apd: 50.85, flow_epe: 0.35, flow_inliers: 58.01}
          St4RTrack: {runtime_s: 1.12, points_epe: 0.41, points_apd: 53.12, flow_epe: 0.21, flow_inliers: 28.46}
          SpatialTrackerV2: {runtime_s: 11.56, points_epe: 0.21, points_apd: 74.46, flow_epe: 0.14, flow_inliers: 50.70}
          Any4D: {runtime_s: 0.50, points_epe: 0.27, points_apd: 67.43, flow_epe: 0.19, flow_inliers: 33.57}
  dense_sf:
    label: tab:dense_sf
    kind: main
    rows_are: methods
    note: "Dense scene flow: EPE, APD and inliers at 0.1 m for dynamic points and scene flow."
    benchmarks:
      kubric4d_dynamic:
        paper_name: Kubric-4D Dynamic Camera
        rows:
          MonST3R + SEA-RAFT: {points_epe: 5.23, points_apd: 2.20, flow_epe: 3.73, flow_inliers: 14.69}
          MASt3R + SEA-RAFT: {points_epe: 6.35, points_apd: 1.92, flow_epe: 1.45, flow_inliers: 13.95}
          VGGT + SEA-RAFT: {points_epe: 11.80, points_apd: 3.60, flow_epe: 11.76, flow_inliers: 14.53}
          MapAnything + SEA-RAFT: {points_epe: 17.65, points_apd: 2.67, flow_epe: 17.70, flow_inliers: 9.16}
          St4RTrack: {points_epe: 2.44, points_apd: 5.79, flow_epe: 1.70, flow_inliers: 11.83}
          Any4D: {points_epe: 1.13, points_apd: 18.14, flow_epe: 0.17, flow_inliers: 83.38}
      kubric4d_static:
        paper_name: Kubric-4D Static Camera
        rows:
          MonST3R + SEA-RAFT: {points_epe: 2.26, points_apd: 6.80, flow_epe: 1.16, flow_inliers: 61.79}
          MASt3R + SEA-RAFT: {points_epe: 2.85, points_apd: 7.58, flow_epe: 1.26, flow_inliers: 53.62}
          VGGT + SEA-RAFT: {points_epe: 1.92, points_apd: 15.01, flow_epe: 0.78, flow_inliers: 86.54}
          MapAnything + SEA-RAFT: {points_epe: 2.82, points_apd: 19.99, flow_epe: 1.75, flow_inliers: 73.33}
          St4RTrack: {points_epe: 2.61, points_apd: 6.53, flow_epe: 0.72, flow_inliers: 20.51}
          Any4D: {points_epe: 1.23, points_apd: 19.53, flow_epe: 0.10, flow_inliers: 87.51}
      vkitti2:
        paper_name: VKITTI-2
        rows:
          MonST3R + SEA-RAFT: {points_epe: 12.31, points_apd: 0.44, flow_epe: 1.21, flow_inliers: 12.93}
          MASt3R + SEA-RAFT: {points_epe: 12.25, points_apd: 2.50, flow_epe: 13.05, flow_inliers: 10.20}
          VGGT + SEA-RAFT: {points_epe: 6.57, points_apd: 2.61, flow_epe: 0.70, flow_inliers: 37.63}
          MapAnything + SEA-RAFT: {points_epe: 8.46, points_apd: 2.42, flow_epe: 1.32, flow_inliers: 13.78}
          St4RTrack: {points_epe: 14.71, points_apd: 0.00, flow_epe: 0.97, flow_inliers: 3.37}
          Any4D: {points_epe: 4.97, points_apd: 11.70, flow_epe: 0.04, flow_inliers: 93.08}
  video_depth:
    label: tab:video_depth
    kind: main
    rows_are: methods
    note: "Video depth: AbsRel and delta < 1.25 (the caption's 'inlier ratio at 1.25%'); rows in three groups, Average = the paper's mean of Bonn, KITTI and Sintel."
    groups:
      DepthCrafter: "a) Video Depth"
      VDA: "a) Video Depth"
      DUSt3R: "b) Feed-Forward + Iterative Optimization"
      MonST3R: "b) Feed-Forward + Iterative Optimization"
      MegaSAM: "b) Feed-Forward + Iterative Optimization"
      SpatialTrackerV2: "b) Feed-Forward + Iterative Optimization"
      CUT3R: "c) Single-Step Feed-Forward"
      VGGT: "c) Single-Step Feed-Forward"
      MapAnything: "c) Single-Step Feed-Forward"
      Any4D: "c) Single-Step Feed-Forward"
    benchmarks:
      video_depth_average:
        paper_name: Average
        derived: "the paper's mean of bonn, kitti and sintel (no benchmark of manifests/benchmarks.yaml)"
        rows:
          DepthCrafter: {abs_rel: 0.15, delta_1.25: 85.23}
          VDA: {abs_rel: 0.17, delta_1.25: 86.90}
          DUSt3R: {abs_rel: 0.26, delta_1.25: 75.83}
          MonST3R: {abs_rel: 0.16, delta_1.25: 82.73}
          MegaSAM: {abs_rel: 0.10, delta_1.25: 87.97}
          SpatialTrackerV2: {abs_rel: 0.09, delta_1.25: 88.80}
          CUT3R: {abs_rel: 0.21, delta_1.25: 80.30}
          VGGT: {abs_rel: 0.13, delta_1.25: 85.85}
          MapAnything: {abs_rel: 0.14, delta_1.25: 84.97}
          Any4D: {abs_rel: 0.13, delta_1.25: 86.28}
      bonn:
        paper_name: Bonn
        rows:
          DepthCrafter: {abs_rel: 0.07, delta_1.25: 97.90}
          VDA: {abs_rel: 0.05, delta_1.25: 98.20}
          DUSt3R: {abs_rel: 0.17, delta_1.25: 83.50}
          MonST3R: {abs_rel: 0.06, delta_1.25: 95.40}
          MegaSAM: {abs_rel: 0.04, delta_1.25: 97.70}
          SpatialTrackerV2: {abs_rel: 0.03, delta_1.25: 98.80}
          CUT3R: {abs_rel: 0.07, delta_1.25: 95.00}
          VGGT: {abs_rel: 0.07, delta_1.25: 97.27}
          MapAnything: {abs_rel: 0.09, delta_1.25: 94.77}
          Any4D: {abs_rel: 0.07, delta_1.25: 97.27}
      kitti:
        paper_name: KITTI
        rows:
          DepthCrafter: {abs_rel: 0.11, delta_1.25: 88.50}
          VDA: {abs_rel: 0.08, delta_1.25: 95.10}
          DUSt3R: {abs_rel: 0.12, delta_1.25: 84.90}
          MonST3R: {abs_rel: 0.08, delta_1.25: 93.40}
          MegaSAM: {abs_rel: 0.07, delta_1.25: 91.60}
          SpatialTrackerV2: {abs_rel: 0.05, delta_1.25: 97.30}
          CUT3R: {abs_rel: 0.10, delta_1.25: 89.90}
          VGGT: {abs_rel: 0.09, delta_1.25: 94.37}
          MapAnything: {abs_rel: 0.09, delta_1.25: 94.26}
          Any4D: {abs_rel: 0.09, delta_1.25: 93.97}
      sintel:
        paper_name: Sintel
        rows:
          DepthCrafter: {abs_rel: 0.27, delta_1.25: 69.30}
          VDA: {abs_rel: 0.37, delta_1.25: 67.40}
          DUSt3R: {abs_rel: 0.48, delta_1.25: 59.10}
          MonST3R: {abs_rel: 0.34, delta_1.25: 59.40}
          MegaSAM: {abs_rel: 0.18, delta_1.25: 74.60}
          SpatialTrackerV2: {abs_rel: 0.20, delta_1.25: 70.30}
          CUT3R: {abs_rel: 0.47, delta_1.25: 56.00}
          VGGT: {abs_rel: 0.24, delta_1.25: 65.90}
          MapAnything: {abs_rel: 0.25, delta_1.25: 65.87}
          Any4D: {abs_rel: 0.24, delta_1.25: 67.59}
  multi_modal:
    label: tab:multi_modal
    kind: ablation
    rows_are: Any4D inputs
    note: "Any4D with auxiliary inputs ('Geometry' = depth, intrinsics and poses); no baselines."
    benchmarks:
      kubric4d_static:
        paper_name: Kubric-4D Static Camera
        rows:
          Images Only: {points_epe: 1.17, points_apd: 21.33, flow_epe: 0.11, flow_inliers: 86.25}
          Images + Geometry: {points_epe: 0.23, points_apd: 80.18, flow_epe: 0.09, flow_inliers: 86.26}
          Images + Doppler: {points_epe: 1.17, points_apd: 21.70, flow_epe: 0.12, flow_inliers: 86.90}
          Images + Geometry + Doppler: {points_epe: 0.23, points_apd: 81.72, flow_epe: 0.09, flow_inliers: 87.27}
      lsfodyssey:
        paper_name: LSFOdyssey
        rows:
          Images Only: {points_epe: 0.28, points_apd: 71.47, flow_epe: 0.12, flow_inliers: 68.03}
          Images + Geometry: {points_epe: 0.19, points_apd: 80.80, flow_epe: 0.12, flow_inliers: 68.71}
          Images + Doppler: {points_epe: 0.29, points_apd: 71.26, flow_epe: 0.11, flow_inliers: 70.32}
          Images + Geometry + Doppler: {points_epe: 0.19, points_apd: 81.10, flow_epe: 0.11, flow_inliers: 71.37}
  representation_ablation:
    label: tab:representation_ablation
    kind: ablation
    rows_are: motion representations
    note: "Any4D's output representation of motion; no baselines."
    benchmarks:
      kubric4d_static:
        paper_name: Kubric-4D Static Camera
        rows:
          Backprojected 2D Flow: {points_epe: 2.14, points_apd: 19.44, flow_epe: 1.16, flow_inliers: 75.69}
          3D Points After Motion: {points_epe: 1.24, points_apd: 17.33, flow_epe: 0.58, flow_inliers: 21.84}
          Egocentric Scene Flow: {points_epe: 1.26, points_apd: 19.43, flow_epe: 0.12, flow_inliers: 85.37}
          Allocentric Scene Flow: {points_epe: 1.23, points_apd: 19.53, flow_epe: 0.10, flow_inliers: 87.51}
      lsfodyssey:
        paper_name: LSFOdyssey
        rows:
          Backprojected 2D Flow: {points_epe: 0.49, points_apd: 57.21, flow_epe: 0.27, flow_inliers: 70.11}
          3D Points After Motion: {points_epe: 0.24, points_apd: 69.30, flow_epe: 0.38, flow_inliers: 21.87}
          Egocentric Scene Flow: {points_epe: 0.24, points_apd: 71.80, flow_epe: 0.14, flow_inliers: 65.13}
          Allocentric Scene Flow: {points_epe: 0.24, points_apd: 73.95, flow_epe: 0.10, flow_inliers: 71.46}
