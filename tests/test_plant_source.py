"""One plant per controller (uwarm_core.plant_source): which engagement and which states are used."""

from __future__ import annotations

from uwarm_core.plant_source import (
    FIRST_REFUSED,
    FOLLOW,
    REFUSED,
    SILENCE_S,
    PlantFollower,
    PlantsHeard,
    plant_instance,
)

RIG, ROGUE = "rig:10:aaaaaa", "laptop:20:bbbbbb"
RIG_GID, ROGUE_GID = b"\x01" * 16, b"\x02" * 16


def test_the_first_plant_heard_is_followed_and_another_refused_once_said():
    f = PlantFollower()
    assert f.admit(RIG, False, 0.0, RIG_GID) == FOLLOW
    assert f.admit(ROGUE, False, 0.5) == FIRST_REFUSED
    assert f.admit(ROGUE, False, 1.5) == REFUSED
    assert f.admit(RIG, False, 1.0, RIG_GID) == FOLLOW
    assert (f.instance, f.total_refused, f.switches) == (RIG, 2, 0)
    assert f.others() == [f"{ROGUE}: 2"]


def test_a_disarmed_second_plant_never_disarms_the_followed_armed_one():
    f = PlantFollower()
    f.admit(RIG, True, 0.0, RIG_GID)
    for t in (0.2, 1.2, 2.2):
        assert f.admit(ROGUE, False, t) != FOLLOW
        assert f.admit(RIG, True, t + 0.1, RIG_GID) == FOLLOW
    assert f.instance == RIG and f.armed


def test_an_armed_plant_is_followed_in_place_of_one_that_is_not():
    f = PlantFollower()
    f.admit(ROGUE, False, 0.0, ROGUE_GID)
    assert f.admit(RIG, True, 0.5, RIG_GID) == FOLLOW
    assert (f.instance, f.states_gid, f.switches) == (RIG, RIG_GID, 1)
    assert f.admit(ROGUE, False, 1.0) == FIRST_REFUSED  # and the disarmed one does not win it back


def test_a_silent_plant_is_replaced_by_the_next_one_heard():
    f = PlantFollower()
    f.admit(RIG, True, 0.0, RIG_GID)
    assert f.admit(ROGUE, False, SILENCE_S - 0.1) == FIRST_REFUSED
    assert f.admit(ROGUE, False, SILENCE_S + 0.1, ROGUE_GID) == FOLLOW
    assert (f.instance, f.armed, f.states_gid) == (ROGUE, False, ROGUE_GID)


def test_states_are_used_only_from_the_followed_plants_publisher():
    f = PlantFollower()
    assert f.admit_state(RIG_GID) == REFUSED  # no plant followed yet: nothing is used
    assert f.total_refused_states == 0
    f.admit(RIG, True, 0.0, RIG_GID)
    assert f.admit_state(RIG_GID) == FOLLOW
    assert f.admit_state(ROGUE_GID) == FIRST_REFUSED
    assert f.admit_state(ROGUE_GID) == REFUSED
    assert f.refused_states == {ROGUE_GID: 2}


def test_a_plant_that_announces_no_states_publisher_has_all_its_states_used():
    f = PlantFollower()
    f.admit(RIG, False, 0.0)
    assert f.admit_state(ROGUE_GID) == FOLLOW and f.admit_state(RIG_GID) == FOLLOW


def test_a_plant_hears_the_others_alive_but_not_itself_nor_the_dead():
    me = plant_instance()
    assert me != plant_instance()  # the token: two plants of one process would differ too
    heard = PlantsHeard(me)
    heard.heard(me, "sim", 0.0)
    assert heard.alive(0.0) == []
    heard.heard(ROGUE, "sim", 1.0)
    assert heard.alive(1.0 + SILENCE_S) == [f"sim plant {ROGUE}"]
    assert heard.alive(1.1 + SILENCE_S) == []


def test_uwarm_status_shows_the_followed_plant_and_names_the_other():
    from uwarm_tools.status import engagement_line, followed, plants_line

    word = {"plant": "sim", "epoch": 1, "deadline_trips": 0, "reason": "", "faults": []}
    rig, rogue = {**word, "instance": RIG, "state": "ARMED"}, {**word, "instance": ROGUE, "state": "DISARMED"}
    e = {**rogue, "plants": {ROGUE: rogue, RIG: rig}}  # the rogue heard first
    loop = {"plant.instance": RIG, "plant.refused": "3", "plant.refused_states": "40"}
    seen = {"adrc_node": {"values": loop}}
    shown = followed(e, seen)
    assert engagement_line(shown).startswith("plant: ARMED")
    line = plants_line(shown, seen)
    assert line is not None and f"sim plant {ROGUE} (DISARMED)" in line and f"follows {RIG}" in line
    assert "REFUSED 3 engagement(s) and 40 joint state(s)" in line
    alone = {**rig, "plants": {RIG: rig}}
    quiet = {"adrc_node": {"values": {**loop, "plant.refused": "0", "plant.refused_states": "0"}}}
    assert plants_line(alone, quiet) is None and followed(alone, quiet) == alone
