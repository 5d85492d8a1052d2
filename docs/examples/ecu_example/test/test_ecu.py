"""The ECU against two virtual injectors, each in its own process, over DDS."""

from injector_sim.testing import STROKE_M

NAMES = ['inj1', 'inj2']


def test_every_injection_starts_at_its_instant_and_opens_fully(virtual_injectors):
    inj = virtual_injectors(names=NAMES, params={'supply_voltage_v': 12.0})
    schedule = inj.record_schedule()         # what the ECU schedules, as the node gets it
    # started disabled: enabled only once the injector node sees its publisher, so no
    # injection goes out before the node listens
    ecu = inj.start_executable('ecu_example', 'ecu', params={
        'injector_node': inj.node_fqn, 'injector_names': NAMES, 'width_s': 0.004,
        'period_s': 0.05, 'enabled': False})
    inj.wait_connected('/ecu', topics=['schedule'])
    assert inj.wait_for(lambda: schedule.publishers() > 0, 10.0)
    start_ns = inj.now_ns()
    inj.set_parameters({'enabled': True}, node='/ecu')

    reports = inj.wait_reports(5, 'inj1', timeout_s=30.0, since_stamp_ns=start_ns)
    assert all(r.fully_opened and r.full_close_s is not None for r in reports)
    assert all(r.max_lift_m <= STROKE_M * 1.001 for r in reports)
    inj.wait_commands(5)                     # counted by the node itself, every injector

    inj.set_parameters({'enabled': False}, node='/ecu')
    ecu.stop()                               # SIGINT; asserts exit code 0
    for name in NAMES:  # in time: started exactly at its instant; late: counted, on receipt
        inj.assert_every_injection_started(name, schedule.of(name))


def test_an_open_coil_stops_the_injector_opening(virtual_injectors):
    inj = virtual_injectors(names=NAMES)
    inj.start_executable('ecu_example', 'ecu', params={'injector_node': inj.node_fqn,
                                                       'injector_names': NAMES})
    inj.wait_reports(2, 'inj2', timeout_s=30.0)
    inj.set_faults({'inj2': 'open_coil'})
    after_ns = inj.now_ns()
    assert not any(r.opened for r in inj.wait_reports(3, 'inj2', timeout_s=30.0,
                                                      since_stamp_ns=after_ns))
    assert all(r.fully_opened for r in inj.wait_reports(3, 'inj1', since_stamp_ns=after_ns))
