/* Host-test stand-in for the firmware headers link_watchdog.c includes:
 * only the names it uses, with the firmware's signatures. */
#pragma once
#include <stdint.h>
#include <stdbool.h>
#include <stdio.h>
typedef uint32_t TickType_t;
#define M2T(X) ((unsigned int)(X))
#define T2M(X) ((unsigned int)(X))
TickType_t xTaskGetTickCount(void);
void vTaskDelayUntil(TickType_t *pxPreviousWakeTime, const TickType_t xTimeIncrement);
#define COMMANDER_PRIORITY_DISABLE   0
#define COMMANDER_PRIORITY_LOWEST    1
#define COMMANDER_PRIORITY_HIGHLEVEL 1
#define COMMANDER_PRIORITY_CRTP      2
#define COMMANDER_PRIORITY_EXTRX     3
uint32_t commanderGetInactivityTime(void);
int commanderGetActivePriority(void);
void commanderRelaxPriority(void);
bool crtpIsConnected(void);
bool crtpCommanderHighLevelIsStopped(void);
int crtpCommanderHighLevelLand(const float absoluteHeight_m, const float duration_s);
int crtpCommanderHighLevelStop(void);
int crtpCommanderHighLevelGoTo(const float x, const float y, const float z, const float yaw, const float duration_s, const bool relative);
bool crtpCommanderHighLevelIsTrajectoryFinished(void);
bool supervisorIsFlying(void);
typedef uint16_t logVarId_t;
logVarId_t logGetVarId(const char* group, const char* name);
static inline bool logVarIdIsValid(logVarId_t varId) { return varId != 0xffffu; }
float logGetFloat(logVarId_t varid);
#define PARAM_GROUP_START(G)
#define PARAM_GROUP_STOP(G)
#define PARAM_ADD(T, N, A)
#define LOG_GROUP_START(G)
#define LOG_GROUP_STOP(G)
#define LOG_ADD(T, N, A)
#define DEBUG_PRINT(fmt, ...) printf("[%6u] " DEBUG_MODULE ": " fmt, (unsigned)xTaskGetTickCount(), ##__VA_ARGS__)
