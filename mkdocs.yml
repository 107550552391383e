# The otrbm documentation site. Build (offline; no plugin fetches anything):
#   .venv/bin/pip install -q -e '.[docs]' && .venv/bin/python -m mkdocs build --strict -d /tmp/otrbm-site
# Preview: .venv/bin/python -m mkdocs serve
site_name: otrbm
site_description: Rule-based myocardial fibres for biventricular hearts with outflow tracts (Doste et al. 2019)
docs_dir: docs
site_dir: site
use_directory_urls: false        # the built site also works opened from disk (file://)
strict: true

theme:
  name: material
  font: false                    # system fonts: no request to a font server, at build or view time
  palette:
    - scheme: default
      primary: indigo
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      primary: indigo
      toggle: {icon: material/brightness-4, name: light mode}
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.highlight
    - toc.follow

# docs/methods/*.md are listed under "Methods" automatically (docs/hooks.py), sorted by file name
nav:
  - Home: index.md
  - Install and conventions: install.md
  - Tutorials:
      - Fibres on your own mesh: tutorials/own-mesh.md
      - Compare with DT-MRI: tutorials/compare-dtmri.md
      - Run an OTVA study: tutorials/otva-study.md
      - Export to openCARP: tutorials/opencarp.md
  - Angle conventions: conventions.md
  - Gallery: gallery.md
  - Guides:
      - The OTVA study: study.md
      - Mesh files: formats.md
      - Architecture: architecture.md
      - Past one machine (PETSc/MPI): petsc.md
      - Speed and memory: performance.md
  - Methods: []
  - Reference:
      - Command line: cli.md
      - Python API:
          - Overview: api/index.md
          - otrbm: api/otrbm.md
          - otrbm.rules: api/rules.md
          - otrbm.mesh: api/mesh.md
          - otrbm.io: api/io.md
          - otrbm.compare: api/compare.md
          - otrbm.simulate: api/simulate.md
          - otrbm.study: api/study.md
          - otrbm.viz: api/viz.md

exclude_docs: |
  *.py
  __pycache__/

validation:
  omitted_files: warn            # every page is in the nav (methods/ by the hook)
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: null          # otrbm's docstrings are prose (reST-flavoured), rendered as written
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_root_toc_entry: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: false
            show_if_no_docstring: false
            show_submodules: false
            show_bases: true

markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - attr_list
  - md_in_html
  - tables
  - pymdownx.details
  - pymdownx.highlight:
      anchor_linenums: false
  - pymdownx.inlinehilite
  - pymdownx.superfences
