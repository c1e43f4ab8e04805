site_name: granrs
site_description: Fast, accurate DEM and coarse graining for 2D packings of polydisperse frictional disks
repo_name: granrs
docs_dir: docs
strict: true
# The hooks are code for the build, not pages: keep them out of the built site.
exclude_docs: |
  /hooks/
# Equations become MathML at build time (why: docs/hooks/mathml.py), so the site
# fetches nothing at view time and its math renders offline.
hooks:
  - docs/hooks/mathml.py

theme:
  name: material
  # No Google Fonts: the site must work offline (the system's fonts are used instead).
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: blue grey
      accent: deep orange

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  # arithmatex finds the math ($...$, $$...$$, \(...\), \[...\]) and wraps it;
  # docs/hooks/mathml.py turns the TeX into MathML (no MathJax, no CDN).
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

extra_css:
  - stylesheets/mathml.css

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [python]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The model: model.md
  - User guide:
      - Scenes and simulations: guide/simulations.md
      - Sleeping disks: guide/sleeping.md
      - Samples and loads: guide/samples.md
      - Coarse graining: guide/coarse-graining.md
      - Analysis: guide/analysis.md
      - Error bars: guide/errors.md
      - Ensembles and the command line: guide/ensembles.md
      - Running on a cluster: guide/cluster.md
      - LAMMPS and OVITO: guide/interop.md
      - Pictures: guide/plotting.md
      - Linear response: linear-response.md
      - Quasi-static response: quasistatic.md
  - Results:
      - What the paper-scale run says: paper.md
      - Performance: performance.md
      - Accuracy and stability: accuracy.md
      - Cost of the protocol: protocol-cost.md
      - Protocol study: protocol-study.md
  - Development: development.md
  - API reference:
      - granrs: reference/granrs.md
      - Simulation and Scene: reference/simulation.md
      - Coarse graining: reference/cg.md
      - Samples and loads: reference/protocol.md
      - Linear response: reference/linear.md
      - Quasi-static response: reference/quasistatic.md
      - Ensembles: reference/ensemble.md
      - Analysis: reference/analysis.md
      - Figures and pictures: reference/figures.md
      - LAMMPS interop: reference/lammps.md
      - Synthetic ensembles: reference/synthetic.md
