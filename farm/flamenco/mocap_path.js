// SPDX-License-Identifier: GPL-3.0-or-later
//
// Mocap Path: a Flamenco 3 job type that bends a library of mocap clips onto their
// paths, one task per shard of the library.
//
// Install: copy this file into the `scripts` folder next to the flamenco-manager
// executable (make the folder if needed) and restart the Manager. Each task runs
//
//   {blender} {blenderArgs} --factory-startup --python BATCH -- apply INPUT --path PATH
//       --out OUT --format FORMAT --feet FEET --progress PROGRESS --shard K/N [--jobs J]
//
// where BATCH is the add-on's batch.py as the Workers see it. The shards are disjoint
// and together hold every clip (batch.py picks a clip's shard from its file name), so
// the tasks share no state and never write the same file; a failed task can be re-run
// alone. `--factory-startup` sits in the Worker's `blendfile` slot: no .blend is opened.

const JOB_TYPE = {
    label: "Mocap Path",
    description: "Bend every BVH clip of a folder onto its path (batch.py apply), in shards",
    settings: [
        { key: "batch_script", type: "string", subtype: "file_path", required: true,
          description: "batch.py of the Mocap Path add-on, as the Workers see it" },
        { key: "input", type: "string", subtype: "dir_path", required: true,
          description: "Folder of clips: .bvh .fbx .glb .gltf .blend (or a glob)" },
        { key: "path", type: "string", required: true,
          description: "Path JSON for every clip, or a folder holding <clip>.json" },
        { key: "out", type: "string", subtype: "dir_path", required: true,
          description: "Existing folder for the results, one file per clip" },
        { key: "format", type: "string", default: "bvh", choices: ["bvh", "blend", "fbx", "glb"],
          description: "Output format (bvh runs on the add-on's core alone)" },
        { key: "feet", type: "string", default: "lock", choices: ["off", "lock"],
          description: "Lock planted feet with leg IK" },
        { key: "progress", type: "string", default: "projected",
          choices: ["projected", "arclength", "time"],
          description: "How far along the path each frame is" },
        { key: "shards", type: "int32", default: 8,
          description: "Number of tasks: the library is split into this many parts" },
        { key: "jobs", type: "int32", default: 0,
          description: "Clips run in parallel inside a task (0: one per Worker core)" },
        { key: "blender_cmd", type: "string", default: "{blender}", visible: "hidden" },
        { key: "blender_args", type: "string", default: "{blenderArgs}", visible: "hidden" },
    ]
};

function shardArguments(settings, index, count) {
    const args = [
        "--python", settings.batch_script, "--",
        "apply", settings.input,
        "--path", settings.path,
        "--out", settings.out,
        "--format", settings.format,
        "--feet", settings.feet,
        "--progress", settings.progress,
        "--shard", `${index}/${count}`,
    ];
    if (settings.jobs > 0) {
        args.push("--jobs", `${settings.jobs}`);
    }
    return args;
}

function compileJob(job) {
    const settings = job.settings;
    const count = settings.shards;
    if (!(count >= 1)) {
        throw `shards must be 1 or more, not ${count}`;
    }
    for (let index = 1; index <= count; index++) {
        const task = author.Task(`mocap-path-${index}-of-${count}`, "blender");
        task.addCommand(author.Command("blender-render", {
            exe: settings.blender_cmd,
            exeArgs: settings.blender_args,
            argsBefore: [],
            blendfile: "--factory-startup",
            args: shardArguments(settings, index, count),
        }));
        job.addTask(task);
    }
}
