# The documentation site: the pages of docs/ and an API reference generated from the docstrings.
# `make docs` builds it into site/ with `mkdocs build --strict`: any warning (a broken link
# between pages, a cross-reference that resolves to nothing, a documented argument the
# signature lacks) fails the build, and `make test` runs it. Nothing is fetched at build time.
site_name: ge-exploration
site_description: Exploration by Distributional RL (Tang & Agrawal 2018), environments, agents and protocol
docs_dir: docs
site_dir: site
exclude_docs: |
  *.py
theme:
  name: mkdocs
  highlightjs: false  # it would load from a CDN; the site works offline
  navigation_depth: 3
markdown_extensions:
  - toc:
      permalink: true
  - admonition
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false  # the house annotates where it helps, not everywhere
            show_submodules: true  # a new module appears in its package's page by itself
            members_order: source
            show_source: false
            show_root_heading: true
            heading_level: 1
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            show_if_no_docstring: false
            extensions:
              - docs/griffe_doctests.py:BareDoctests
nav:
  - Home: index.md
  - Guide:
      - Environments: environments.md
      - Agents: agents.md
      - DDPG with randomized critics: ddpg.md
      - GE on a bandit: bandit.md
      - The evaluation protocol: protocol.md
  - Evidence:
      - "GE's weight widths, priors and hold": ge-widths.md
      - Deviations from the papers: deviations.md
      - Speed: speed.md
  - API reference:
      - ge_envs: api/ge_envs.md
      - ge_agents: api/ge_agents.md
      - eval_protocols: api/eval_protocols.md
