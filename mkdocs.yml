site_name: HWROM
site_description: Self-organising robot societies on Zenoh, after the Hierarchical-Web Recursive Organization Model
repo_url: ""
docs_dir: docs
strict: true
theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy, search.highlight]
hooks:
  - docs/hooks/reference.py
exclude_docs: |
  hooks/
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            docstring_style: google
            show_root_heading: true
            members_order: source
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - How-to guides:
      - Attach to a running society: howto/attach.md
      - Run a cluster: howto/clusters.md
      - Break a society on purpose: howto/faults.md
      - Write your own task kind: howto/own-kind.md
      - Run across several hosts: howto/hosts.md
  - Reference:
      - Command line: reference/cli.md
      - Python API: reference/api.md
      - Messages: reference/messages.md
      - Key expressions: reference/keys.md
      - File formats: reference/files.md
  - Explanation:
      - The paper and where it lives: explanation/paper.md
      - Architecture: architecture.md
      - Protocol: protocol.md
      - The horizontal web: web.md
      - The world: world.md
      - Clusters and the supervisor: cluster.md
      - The fault harness: harness.md
      - Security: security.md
      - The view: view.md
      - Performance: performance.md
