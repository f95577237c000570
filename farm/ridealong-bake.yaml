# Ridealong: bake the shots of a batch manifest on a farm (Open Job Description 2023-09, as
# AWS Deadline Cloud runs it). One task per shot, each running scripts/bake.py on its shot alone
# (independent, retried alone, spread over workers); then one task gathers the shots' reports
# into ReportDir/summary.json and fails if a shot failed. scripts/farm_submit.py fills in the
# parameters from a manifest and checks the template. What each shot writes is the manifest's:
# a shot's layer, loop, amount and reduce keys (as --layer, --loop, --amount, --reduce) bake it as a
# layer over the authored action, a seamless loop, a share of the motion, or with fewer keys.
specificationVersion: jobtemplate-2023-09
name: "Ridealong bake: {{Param.ShotCount}} shots"
parameterDefinitions:
  - name: Manifest
    type: PATH
    objectType: FILE
    dataFlow: IN
    description: The batch manifest (JSON or TOML), as for bake.py --batch.
  - name: ShotCount
    type: INT
    minValue: 1
    description: How many shots the manifest lists (one task each).
  - name: ReportDir
    type: PATH
    objectType: DIRECTORY
    dataFlow: OUT
    description: Where each shot's report (shot-N.json) and the summary go.
  - name: Python
    type: STRING
    default: python3
    description: The Python with the bpy module (or a Blender binary's bundled Python) that runs bake.py.
  - name: BakeScript
    type: PATH
    objectType: FILE
    dataFlow: IN
    description: Ridealong's scripts/bake.py on the workers.
steps:
  - name: Bake
    parameterSpace:
      taskParameterDefinitions:
        - name: Shot
          type: INT
          range: "1-{{Param.ShotCount}}"
    script:
      actions:
        onRun:
          command: "{{Param.Python}}"
          args:
            - "{{Param.BakeScript}}"
            - "--batch"
            - "{{Param.Manifest}}"
            - "--shot"
            - "{{Task.Param.Shot}}"
            - "--reports"
            - "{{Param.ReportDir}}"
          # A cancelled or preempted task gets SIGTERM first: bake.py then removes its
          # temporary files and writes nothing, so a retry starts clean.
          cancelation:
            mode: NOTIFY_THEN_TERMINATE
            notifyPeriodInSeconds: 30
  - name: Gather
    dependencies:
      - dependsOn: Bake
    script:
      actions:
        onRun:
          command: "{{Param.Python}}"
          args:
            - "{{Param.BakeScript}}"
            - "--batch"
            - "{{Param.Manifest}}"
            - "--gather"
            - "{{Param.ReportDir}}"
