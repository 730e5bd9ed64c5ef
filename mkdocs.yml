site_name: pitchcal
site_description: Soccer broadcast camera calibration from single frames and from video
docs_dir: docs
strict: true
exclude_docs: |
  _griffe/

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - Python API: python-api.md
  - Command line: cli.md
  - Throughput: throughput.md
  - Real footage: real-footage.md
  - Measured results: results.md
  - Players in metres: players.md
  - "Video: frame counts and files": video_io.md
  - "Homography IoU (WC14)": homography-iou.md
  - "Reliability: locks, exit codes, fuzzing": reliability.md
  - "Video: the stabiliser, keyframes, summary.json": video.md
  - Training: training.md
  - Known limits: limits.md
  - Layout and design: layout.md
  - API reference:
      - Calibrator: reference/calibrator.md
      - pitchcal.pipeline: reference/pipeline.md
      - pitchcal.camera: reference/camera.md
      - pitchcal.pitch: reference/pitch.md
      - pitchcal.calibrate: reference/calibrate.md
      - pitchcal.evidence: reference/evidence.md
      - pitchcal.geometry: reference/geometry.md
      - pitchcal.evaluate: reference/evaluate.md
      - pitchcal.video: reference/video.md
      - pitchcal.synth: reference/synth.md
      - pitchcal.datasets: reference/datasets.md
      - pitchcal.models: reference/models.md
      - pitchcal.players: reference/players.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.superfences:
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            extensions:
              - docs/_griffe/rst_roles.py:RstRoles
            show_source: false
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            members_order: source
            show_if_no_docstring: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            filters: ["!^_"]
