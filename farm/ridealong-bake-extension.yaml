# Ridealong: bake the shots of a batch manifest on a farm whose workers have Blender with the
# Ridealong extension installed and enabled (Open Job Description 2023-09, as AWS Deadline Cloud
# runs it). The same job as farm/ridealong-bake.yaml, run by the Blender binary's own command
# line instead of scripts/bake.py: one task per shot (`blender -b --command ridealong shot`), then
# one task gathering the shots' reports into ReportDir/summary.json (`ridealong gather`), which
# fails if a shot failed. scripts/farm_submit.py --blender fills in the parameters from a
# manifest and checks the template. The manifest's layer, loop, amount and reduce keys bake a
# shot as a layer, a seamless loop, a share of the motion, or with fewer keys.
specificationVersion: jobtemplate-2023-09
name: "Ridealong bake (Blender extension): {{Param.ShotCount}} shots"
parameterDefinitions:
  - name: Manifest
    type: PATH
    objectType: FILE
    dataFlow: IN
    description: The batch manifest (JSON or TOML), as for `ridealong batch`.
  - name: ShotCount
    type: INT
    minValue: 1
    description: How many shots the manifest lists (one task each).
  - name: ReportDir
    type: PATH
    objectType: DIRECTORY
    dataFlow: OUT
    description: Where each shot's report (shot-N.json) and the summary go.
  - name: Blender
    type: STRING
    default: blender
    description: The Blender binary on the workers, with the Ridealong extension enabled in its preferences.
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
          command: "{{Param.Blender}}"
          args:
            - "-b"
            - "--command"
            - "ridealong"
            - "shot"
            - "{{Param.Manifest}}"
            - "{{Task.Param.Shot}}"
            - "--reports"
            - "{{Param.ReportDir}}"
          cancelation:
            mode: NOTIFY_THEN_TERMINATE
            notifyPeriodInSeconds: 30
  - name: Gather
    dependencies:
      - dependsOn: Bake
    script:
      actions:
        onRun:
          command: "{{Param.Blender}}"
          args:
            - "-b"
            - "--command"
            - "ridealong"
            - "gather"
            - "{{Param.Manifest}}"
            - "{{Param.ReportDir}}"
