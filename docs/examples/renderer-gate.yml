# Gate renderer changes with ese-toolkit: render N short runs with the pull
# request's renderer, compare them against the main branch's saved analysis,
# and fail the job on a regression or a biased candidate (exit code 1).
name: renderer-gate

on:
  pull_request:
  push:
    branches: [main]

jobs:
  gate:
    runs-on: ubuntu-latest
    env:
      RUNS: 40        # independent short renders per scene
      SPP: 64         # samples per pixel of each run
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install
        run: |
          pip install ese-toolkit
          pip install -e .          # your renderer

      # Your renderer: N runs, one seed per run, time and spp in <stem>.json.
      - name: Render candidate runs
        run: |
          mkdir -p candidate/renders
          for k in $(seq 0 $((RUNS - 1))); do
            ./build/myrenderer scenes/cbox.xml --spp "$SPP" --seed "$k" \
              --out "candidate/renders/run_$(printf %04d "$k").exr" --stats-json "candidate/renders/run_$(printf %04d "$k").json"
          done

      - name: Restore the baseline analysis of main
        id: baseline
        uses: actions/cache/restore@v4
        with:
          path: baseline-analysis
          key: ese-baseline-${{ hashFiles('scenes/**') }}

      - name: Gate against the baseline
        if: github.event_name == 'pull_request' && steps.baseline.outputs.cache-hit == 'true'
        run: |
          ese compare baseline-analysis candidate/renders \
            --reference scenes/cbox-reference.exr \
            --alpha 0.01 --out gate --junit gate/compare-junit.xml  # verdict.json + report.html, pass or fail; job summary automatic

      - name: Bias check against the reference
        if: github.event_name == 'pull_request'
        run: ese check candidate/renders --reference scenes/cbox-reference.exr --out gate/check --junit gate/check-junit.xml

      # On main, the candidate becomes the next baseline.
      - name: Analyse as the new baseline
        if: github.event_name == 'push'
        run: ese analyze candidate/renders --reference scenes/cbox-reference.exr --out baseline-analysis --no-plots -q
      - uses: actions/cache/save@v4
        if: github.event_name == 'push'
        with:
          path: baseline-analysis
          key: ese-baseline-${{ hashFiles('scenes/**') }}

      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: renderer-gate
          path: gate/
