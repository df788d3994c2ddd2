# ParallelDomain-4D (GCD's driving data): source and licence, as data (read by
# datagen/converters/paralleldomain4d.py). --root is GCD's ParallelDomain-4D/data folder (or its parent)
# with scene_%06d/ folders in TRI's DGP layout; every scene found is converted.

dataset: paralleldomain4d
source:
  name: ParallelDomain-4D (GCD release)
  version: "GCD ParallelDomain-4D, 1600 scenes x 19 cameras x 50 frames"   # verified: basilevh/gcd data-gen/convert_pcl_pardom.py main (end_idx=1600, default_views 19, default_frames 50)
  homepage: https://gcd.cs.columbia.edu/#datasets
  paper: "Van Hoorick, Wu, Lu, Sargent, Saxena, Jones, Wang, Vondrick, Tokmakov, Sanchez. Generative Camera Dolly: Extreme Monocular Dynamic Novel View Synthesis. ECCV 2024"
  licence: "CC BY-NC-SA 4.0 (unverified: as a third-party dataset inventory quotes it, not read from the GCD page here)"
  metric: true
  cameras: [camera0, camera1, camera2, camera3, camera4, camera5, camera6, camera7, camera8, camera9, camera10,
            camera11, camera12, camera13, camera14, camera15, yaw-0, yaw-60, yaw-neg-60]   # verified: convert_pcl_pardom.py comment "Typically camera0 - camera15, yaw-0, yaw-60, and yaw-neg-60"
  frame_numbers: "t * 10 + 5, %018d"            # verified: convert_pcl_pardom.py process_example
  depth: "npz key 'data', float planar depth (m)"   # verified: convert_pcl_pardom.py + data_utils.unproject_pixels_to_points (used as z)
  frame_rate_hz: null                            # not stated by the sources reached; timestamps are written null

# GCD's own train/val/test split is eval/list/pardom_datasplit.json in basilevh/gcd (not copied here:
# the Any4D paper trains on ParallelDomain-4D for geometry only and evaluates nothing on it).
splits: {}

known_issues:
  - "not every datum's files exist in the release (GCD convert_pcl_pardom.py: '40 out of 50 means at least 80% of PD data is available'); --missing-files skip (default) counts and skips them"
  - "camera axes of datum.image.pose taken as OpenCV (as GCD's unprojection and MapAnything's converter use them); not checked on a real scene here"
  - "frame rate unknown: no timestamps, so no Doppler or time-based sampling"
