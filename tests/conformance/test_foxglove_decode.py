"""Foxglove's own readers decode every message of a run with its 3-D scene: @mcap/core reads the file and
@foxglove/rosmsg2-serialization each message from the schema the file carries; the embedded link meshes load in
three.js' GLTFLoader (what Foxglove's 3D panel loads a glTF model with) and, turned as Foxglove turns every glTF,
span the same box as UR's own z-up meshes. Runs under node when FOLLOW_FOXGLOVE_NODE_MODULES names a folder holding
those npm packages (`npm install @mcap/core @mcap/nodejs @mcap/support @foxglove/rosmsg
@foxglove/rosmsg2-serialization three`); skips otherwise."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from follow.formats import meshes
from follow.formats.mcap_reader import index_mcap
from follow.kinematics import UR5
from tests.conftest import run_cli

MODULES = os.environ.get("FOLLOW_FOXGLOVE_NODE_MODULES", "")

CHECK = """
import { McapIndexedReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { open } from "node:fs/promises";

const handle = await open(process.argv[2], "r");
const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(handle),
                                                    decompressHandlers: await loadDecompressHandlers() });
const decoders = new Map();
for (const [id, ch] of reader.channelsById) {
  const schema = reader.schemasById.get(ch.schemaId);
  decoders.set(id, { topic: ch.topic,
                     reader: new MessageReader(parse(new TextDecoder().decode(schema.data), { ros2: true })) });
}
const counts = {};
let tcp = null, tf = null;
for await (const m of reader.readMessages()) {
  const { topic, reader: r } = decoders.get(m.channelId);
  const msg = r.readMessage(m.data);
  counts[topic] = (counts[topic] ?? 0) + 1;
  if (topic === "/tf" && tf === null) tf = msg.transforms.map((t) => t.child_frame_id);
  if (topic === "/follow/tcp_pose" && tcp === null) tcp = msg.header.frame_id;
}
console.log(JSON.stringify({ counts, tf, tcp }));
await handle.close();
"""


def _node_json(name: str, script_text: str, run: Path) -> Any:
    """Run ``script_text`` under node on ``run`` (written beside node_modules, so node resolves the packages) and
    parse what it prints."""
    script = Path(MODULES) / name
    script.write_text(script_text)
    try:
        out = subprocess.run(["node", str(script), str(run)], capture_output=True, text=True, timeout=120, check=True)
    finally:
        script.unlink(missing_ok=True)
    return json.loads(out.stdout)


@pytest.mark.skipif(not MODULES or shutil.which("node") is None,
                    reason="set FOLLOW_FOXGLOVE_NODE_MODULES to a folder with Foxglove's npm readers (and have node)")
def test_foxglove_readers_decode_every_message_of_a_scene_run(short_recording: Path, tmp_path: Path) -> None:
    run = tmp_path / "run.mcap"
    run_cli("replay", str(short_recording), "--profile", "robust", "-o", str(run))
    result = _node_json("follow_check_run.mjs", CHECK, run)
    assert result["counts"] == index_mcap(run).counts  # every message of every topic decoded
    assert result["tf"][0] == "shoulder_link" and result["tcp"] == "base"


MESH_CHECK = """
import { McapIndexedReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { open } from "node:fs/promises";
import * as THREE from "three";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";

const handle = await open(process.argv[2], "r");
const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(handle),
                                                    decompressHandlers: await loadDecompressHandlers() });
const out = {};
for await (const m of reader.readMessages({ topics: ["/follow/robot_meshes"] })) {
  const schema = reader.schemasById.get(reader.channelsById.get(m.channelId).schemaId);
  const msg = new MessageReader(parse(new TextDecoder().decode(schema.data), { ros2: true })).readMessage(m.data);
  for (const e of msg.entities) {
    const model = e.models[0];
    const data = model.data.buffer.slice(model.data.byteOffset, model.data.byteOffset + model.data.byteLength);
    const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(data, "", resolve, reject));
    gltf.scene.rotateX(Math.PI / 2);  // Foxglove's ModelCache turns every glTF into its z-up world
    gltf.scene.updateMatrixWorld(true);
    const box = new THREE.Box3().setFromObject(gltf.scene);
    out[e.frame_id] = { locked: e.frame_locked, media: model.media_type, min: box.min.toArray(), max: box.max.toArray() };
  }
}
console.log(JSON.stringify(out));
await handle.close();
"""


@pytest.mark.skipif(not MODULES or shutil.which("node") is None or not (Path(MODULES) / "node_modules/three").is_dir(),
                    reason="set FOLLOW_FOXGLOVE_NODE_MODULES to a folder with Foxglove's npm readers and three.js")
@pytest.mark.skipif(not meshes.link_meshes(UR5), reason=f"no UR5 meshes here ({meshes.INSTALL_HINT})")
def test_the_embedded_meshes_load_in_foxgloves_gltf_loader_upright(short_recording: Path, tmp_path: Path) -> None:
    run = tmp_path / "run.mcap"
    run_cli("replay", str(short_recording), "--profile", "robust", "-o", str(run))
    loaded = _node_json("follow_check_meshes.mjs", MESH_CHECK, run)
    want = meshes.link_meshes(UR5)
    assert list(loaded) == [m.link for m in want]
    for mesh in want:
        got = loaded[mesh.link]
        assert got["locked"] and got["media"] == "model/gltf-binary"
        assert abs(got["min"] - mesh.vertices_m.min(axis=0)).max() < 1e-6  # upright: the same box as UR's z-up mesh
        assert abs(got["max"] - mesh.vertices_m.max(axis=0)).max() < 1e-6
