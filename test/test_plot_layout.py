"""Plot layouts name every array element as the code orders them; the shipped layouts and doc/plotting.md agree
with the generator; generator bags store absolute topic names."""
from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

from hdi_detector.features.definitions import feature_names
from hdi_detector.system.plot_layout import DEFAULT_CLASSES, foxglove, plotjuggler, series

ROOT = Path(__file__).resolve().parents[1]
META = json.loads((ROOT / 'hdi_detector' / 'models' / 'default.json').read_text())['meta']


def test_series_index_the_model_order():
    groups = series('six', ('none', 'twist'))
    feats = groups['features (raw, before z-scoring)']
    assert [(p, label.split(' ')[0]) for _, p, label in feats] == [
        (f'values[{k}]', n) for k, n in enumerate(feature_names('six'))]
    assert [(p, label) for _, p, label in groups['class probabilities']] == [
        ('probabilities[0]', 'p(none)'), ('probabilities[1]', 'p(twist)')]


def test_shipped_layouts_are_the_generated_ones_for_the_default_model():
    assert META['feature_set'] == 'six_ez' and tuple(META['class_names']) == DEFAULT_CLASSES
    fox = json.loads((ROOT / 'doc' / 'layouts' / 'hdi_foxglove.json').read_text())
    assert fox == foxglove(META['feature_set'], DEFAULT_CLASSES)
    labels = {p['value']: p['label'] for panel in fox['configById'].values() for p in panel['paths']}
    assert labels['/features.values[4]'].startswith('motor_cw') and labels['/detection.probabilities[1]'] == 'p(pull)'
    xml = (ROOT / 'doc' / 'layouts' / 'hdi_plotjuggler.xml').read_text()
    assert xml == plotjuggler(META['feature_set'], DEFAULT_CLASSES)
    root = ET.fromstring(xml)
    snippets = {s.get('name'): s.findtext('linked_source') for s in root.iter('snippet')}
    assert snippets['p(pull)'] == '/detection/probabilities[1]'
    assert snippets['z_error_m [m]'] == '/features/values[6]'
    curves = {c.get('name') for c in root.iter('curve')}
    assert curves == set(snippets)          # every plotted curve is a named series


def test_plotting_doc_table_matches_the_default_model():
    text = (ROOT / 'doc' / 'plotting.md').read_text()
    for k, name in enumerate(META['feature_names']):
        assert f'| `/features.values[{k}]` | {name}' in text
    for k, name in enumerate(META['class_names']):
        assert f'| `/detection.probabilities[{k}]` | p({name})' in text


def test_generator_bags_store_absolute_topic_names(tmp_path):
    from hdi_detector.rosio.bag import read_bag
    from hdi_detector.sim.bag import write_flight_bag
    from hdi_detector.sim.scenario import load_scenario
    from hdi_detector.sim.simulator import run_scenario
    import dataclasses
    import yaml
    sc = dataclasses.replace(load_scenario('hover'), duration_s=1.0)
    write_flight_bag(run_scenario(sc, seed=0), tmp_path / 'b')
    meta = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    names = [t['topic_metadata']['name'] for t in meta['topics_with_message_count']]
    assert names and all(n.startswith('/') for n in names), names
    assert 'imu/data_raw' in read_bag(tmp_path / 'b', topics=['imu/data_raw'])   # readers take either spelling
